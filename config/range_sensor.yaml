# A laser altimeter in the loop (docs/ground.md): the simulators fly it (nadir beam plus a beam tilted 70 deg
# forward, 25 Hz each, 5 cm noise, 200 m range) and the guidance fuses it with the DEM in the terrain
# estimator, flying h_c above the estimated ground with its floor kept 2 sigma of the estimate above h_min.
#   bash scripts/tfnmpc.sh run --params config/ground_error.yaml --params config/range_sensor.yaml
#   bash scripts/tfnmpc.sh mission --params-file config/ground_error.yaml --params-file config/range_sensor.yaml
/**:
  ros__parameters:
    range:
      enabled: true
      forward_beam: true
    estimator:
      enabled: true
