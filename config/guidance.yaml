# guidance node settings. Solver settings are guidance.* (paper Table 2 defaults in tfnmpc_ros/core/params/).
guidance:
  ros__parameters:
    node:
      max_state_age_s: 0.3
      reset_on_new_terrain: true
      diagnostics_period_s: 1.0
      max_future_s: 0.2
      state_reliability: best_effort
      history_length: 6000
