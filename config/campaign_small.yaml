# A small example campaign (tfnmpc_ros/app/campaign/spec.py has the schema): 4 random 1 km paths over the
# bundled DEM x 1 seed x 3 settings on the point-mass model, under a minute on 2 cores:
#   bash scripts/tfnmpc.sh tfnmpc campaign --campaign config/campaign_small.yaml --out out/campaign_small
# Add `--params config/truth_windy.yaml` (and `seeds: 3` below) to fly the truth model in wind.
campaign:
  seed: 1
  paths:
    random: {count: 4, length_m: 1000.0, margin_m: 100.0}
  seeds: 1
  settings:
    - {name: paper, design: paper}                  # config/paper.yaml: 2 s uniform preview, no floor
    - {name: terrain_safe}                          # the defaults
    - {name: h_min_15, overrides: {guidance.min_clearance_m: 15.0}}
