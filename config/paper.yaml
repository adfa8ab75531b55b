# The paper's own design (section 3.2, Table 2): a uniform grid of N = 20 steps of 0.1 s (2 s preview)
# no clearance floor, no path plan, solved by IPOPT (the reference solver). Use it as an extra params file to reproduce the paper:
#   bash scripts/tfnmpc.sh run --params config/paper.yaml
#   bash scripts/tfnmpc.sh mission --params-file config/paper.yaml
# The defaults (tfnmpc_ros/core/params/) are the terrain-safe design instead; see docs/terrain-safety.md.
/**:
  ros__parameters:
    guidance:
      horizon_steps: 20
      step_s: 0.1
      fine_steps: 20
      floor_enabled: false
      plan_enabled: false
      solver: ipopt
