# sim node settings. mode: realtime (wall clock) or accelerated (publishes /clock, lockstep with the
# guidance; run every node with use_sim_time:=true). Integrator settings are sim.* (tfnmpc_ros/core/params/).
sim:
  ros__parameters:
    node:
      mode: realtime
      publish_rate_hz: 50.0
      lockstep_timeout_s: 5.0
      wait_for_guidance: true
      start_subscribers: 1
      diagnostics_period_s: 1.0
      command_timeout_s: 0.3
      history_length: 6000
