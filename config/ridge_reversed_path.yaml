# config/ridge_path.yaml flown the other way (west across the same ridges), where the long climbs come
# first: the case where the held attitude has the least authority. Use it as an extra params file:
#   bash scripts/tfnmpc.sh run --params config/truth_model.yaml --params config/envelope.yaml --params config/ridge_reversed_path.yaml
/**:
  ros__parameters:
    terrain:
      waypoints: [-84.219754, 36.6, -84.25, 36.6]
