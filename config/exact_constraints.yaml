# Exact input constraints (docs/truth-model.md): the guidance bounds the rotor thrusts
# T_R, T_F themselves through eq (14)-(15) at every predicted state, with the attitude held and D, L
# from the aero model, instead of the paper's box bounds on u (eq 26-27). Use as an extra params file:
#   bash scripts/tfnmpc.sh run --params config/truth_model.yaml --params config/exact_constraints.yaml
/**:
  ros__parameters:
    guidance:
      input_constraints: exact
      solver: ipopt   # the SQP back-ends do not converge on the thrust constraints (docs/truth-model.md)
