# The terrain estimator looking ahead (docs/ground.md), on top of config/range_sensor.yaml: the forward beam
# stabilised and aimed 150 m ahead at the terrain model's ground (a gimballed altimeter), and 20 m kept over
# ground no return has seen yet where the DEM climbs too steeply for the vehicle to climb over what the beam
# finds there (estimator.unseen_grade): room for canopy and DEM error on the climbs a vehicle flies at its limit.
#   bash scripts/tfnmpc.sh run --params config/ground_error.yaml --params config/range_sensor.yaml \
#       --params config/look_ahead.yaml
/**:
  ros__parameters:
    range:
      forward_aim_m: 150.0
    estimator:
      unseen_allowance_m: 20.0
