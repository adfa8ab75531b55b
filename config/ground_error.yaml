# Scenario S (docs/ground.md): the true ground differs from the DEM by the size published for the bundled
# kind of DEM (SRTM 3 arc-second: metres of error, correlated over hundreds of metres). Add it to any run:
#   bash scripts/tfnmpc.sh run --params config/ground_error.yaml
#   bash scripts/tfnmpc.sh run --params config/ground_error.yaml --params config/range_sensor.yaml
/**:
  ros__parameters:
    truth:
      ground_bias_m: 3.0                # the DEM is 3 m below the ground on average
      ground_error_sigma_m: 5.0         # plus an error field of 5 m RMS ...
      ground_error_correlation_m: 300.0 # ... correlated over 300 m (exponential covariance)
      ground_seed: 1
