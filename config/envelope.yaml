# The envelope guidance (docs/envelope.md): the guidance plans with the airframe's real flight envelope
# (rotor thrusts as inputs within Table 1's limits, lift and drag from the aero model at the held
# attitude, m g sin gamma kept, V_min <= V_T <= V_max) instead of the paper's point mass. Add it to a
# truth-model run:
#   bash scripts/tfnmpc.sh run --params config/truth_model.yaml --params config/envelope.yaml
/**:
  ros__parameters:
    guidance:
      model: envelope
      plan_tube_m: 5.0   # follow the path plan where the terrain turns harder than the preview sees
      escape: true       # leave the held attitude (up to escape_pitch_rad) only when the band cannot keep h_min
