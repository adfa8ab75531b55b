# Experimental: the terrain-safe design plus a terminal cost towards a coarse whole-path plan
# (core/plan.py, README "Path plan"). Use it as an extra params file:
#   bash scripts/tfnmpc.sh run --params config/path_plan.yaml
/**:
  ros__parameters:
    guidance.plan_enabled: true
