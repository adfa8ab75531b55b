# bench/bench_steep.py: the guidance on steep terrain. 30 random 2.7 km lines on each of the bundled DEM
# and the two steep public DEMs beside this repository (../shared/dems: an Alpine 10 m DEM and an ASTER
# 30 m DEM of a Patagonian glacier; sources and licences in their README) x 6 settings, still air:
#   - the point mass: the paper's design, the default design and the whole-path optimum;
#   - the real airframe (the truth model with config/envelope.yaml): the envelope guidance with the
#     attitude held and with the escape, both with the node's tick budget emulated;
#   - the flyability verdict of each path, with its whole-path optima (attitude held, pitch free) on the
#     path plan's 1 s grid: the real airframe's yardsticks.
# Tables: docs/envelope.md ("Steep terrain") and docs/campaigns.md.
#   .venv/bin/python bench/bench_steep.py --markdown docs/envelope.md
#   bash scripts/tfnmpc.sh tfnmpc campaign --campaign config/campaign_steep.yaml --out out/campaign_steep
campaign:
  seed: 28
  dems:
    - jacksboro_fault_dem.tif
    - ../../shared/dems/alpine_arzleralm_dem.tif
    - ../../shared/dems/patagonia_exploradores_dem.tif
  paths:
    random: {count: 30, length_m: 2700.0, margin_m: 100.0}
  seeds: 1
  settings:
    - {name: paper, design: paper}
    - {name: default}
    - {name: optimum, design: optimum}
    - name: envelope_held
      tick_budget: emulated
      overrides: {sim.model: longitudinal, guidance.model: envelope, guidance.plan_tube_m: 5.0}
    - name: envelope_escape
      tick_budget: emulated
      overrides: {sim.model: longitudinal, guidance.model: envelope, guidance.plan_tube_m: 5.0, guidance.escape: true}
    - {name: verdict, design: verdict}   # with the optima held and pitch free (plan grid): the yardsticks
  require_clearance: []
