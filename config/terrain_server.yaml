# terrain_server node settings. Terrain fit settings are terrain.* (defaults in tfnmpc_ros/core/params/), e.g.
#   terrain:
#     waypoints: [-84.2550, 36.5640, -84.2250, 36.5640]   # lon, lat pairs, floats
terrain_server:
  ros__parameters:
    node:
      diagnostics_period_s: 1.0
      verdict: true   # the flyability verdict of each model on /tfnmpc/flyability (docs/envelope.md)
