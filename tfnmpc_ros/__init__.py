"""tfnmpc_ros: NMPC terrain-following guidance for a tilt-rotor UAV (ROS 2 Jazzy).

Layers, each importing only the ones below it (docs/architecture.md, checked by test_architecture):
  app      commands and studies (cli, launcher, survey mission, campaigns, truth table)
  bag      MCAP recording, replay, reports and the replay check, in the rosbag2 layout
  nodes    the ROS 2 nodes: parameters, message <-> array conversion, calls into core
  plots    figures shared by bag reports and applications
  core     the ROS-free math: params < terrain < vehicle < guidance < mission
"""
