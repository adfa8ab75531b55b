# Vehicle parameters, paper Table 1, for every node (/**). Floats must be written as floats (75.0).
/**:
  ros__parameters:
    vehicle:
      mass_kg: 18.7
      nominal_speed_mps: 25.0
      nominal_drag_n: 22.9
      nominal_lift_n: 172.6
      rear_thrust_min_n: 0.0
      rear_thrust_max_n: 75.0
      front_thrust_min_n: 0.0
      front_thrust_max_n: 45.0
      min_speed_mps: 22.0
      gravity_mps2: 9.81
