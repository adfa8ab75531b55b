"""The ROS 2 nodes: terrain_server, guidance, sim, and the in-process run monitor.

Each declares its parameters (with descriptions, from core.params), converts messages to arrays and
back (convert), calls the core and publishes and logs. No guidance decision is made here.
May import: plots, core, rclpy and the standard message packages.
"""
