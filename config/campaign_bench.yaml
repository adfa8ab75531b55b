# bench/bench_campaign.py: the paper design against the terrain-safe design, 50 random 800 m paths x
# 2 wind/noise seeds x 2 settings = 200 runs on the longitudinal truth model in wind (5 m/s headwind,
# light Dryden turbulence, state noise) with the exact thrust constraints (docs/truth-model.md: with
# the paper's u-box the truth model is asked for thrust it does not have). Table: docs/campaigns.md.
#   .venv/bin/python bench/bench_campaign.py --yardstick --markdown docs/campaigns.md
#   bash scripts/tfnmpc.sh tfnmpc campaign --campaign config/campaign_bench.yaml --out out/campaign_bench
campaign:
  seed: 1
  params: [truth_model.yaml, truth_windy.yaml, exact_constraints.yaml]   # relative to this folder
  paths:
    random: {count: 50, length_m: 800.0, margin_m: 100.0}
  seeds: 2
  settings:
    - {name: paper, design: paper}     # the paper's grid (N = 20 x 0.1 s), no floor, no plan; IPOPT
    - {name: terrain_safe}             # the defaults: 15.8 s preview, clearance floor, path plan
