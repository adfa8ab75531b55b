# The terrain-safe design without the path plan's terminal cost (docs/terrain-safety.md), for comparison:
#   bash scripts/tfnmpc.sh run --params config/no_path_plan.yaml
/**:
  ros__parameters:
    guidance.plan_enabled: false
