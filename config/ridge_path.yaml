# Stress case: a 2706 m straight path due east across the ridge-and-valley terrain of the bundled DEM
# (185 m of relief). Use it as an extra params file:
#   bash scripts/tfnmpc.sh run --params config/ridge_path.yaml
#   bash scripts/tfnmpc.sh mission --params-file config/ridge_path.yaml
# With the Table 1 thrust limits the vehicle cannot follow this terrain (it can push over at only
# ~0.023 rad/s): the inputs sit on their bounds most of the time, V_T rides its 22 m/s limit, and the
# paper's cost (no clearance constraint) lets |h - h_r| reach ~77 m. No bound is ever violated.
/**:
  ros__parameters:
    terrain:
      waypoints: [-84.25, 36.6, -84.219754, 36.6]
