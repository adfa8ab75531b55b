# Fly the longitudinal truth model (docs/truth-model.md) instead of the paper's point mass:
#   bash scripts/tfnmpc.sh run --params config/truth_model.yaml
#   bash scripts/tfnmpc.sh mission --params-file config/truth_model.yaml
# Add config/truth_windy.yaml for wind, turbulence and state noise.
/**:
  ros__parameters:
    sim:
      model: longitudinal
