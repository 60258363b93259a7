# Sweep "payload_stiffness" (issue 11, docs/sweep.md): how the unknown payload and an FE
# stiffness error affect both controllers. 4 payloads x 3 stiffness scales x 2 controllers
# = 24 in-process runs of the paper's quintic motion (trajectory/config/reference.yaml,
# 1.5 s) on the "paper, as printed" set, 3.5 s each (the 5 kg regression run of the
# controller README diverges at t ~ 3.0 s: a result row with status diverged).
#
#   scripts/twin sweep ws/src/twin_analysis/config/sweeps/payload_stiffness.yaml --out DIR
#
# structure.stiffness_scale multiplies the plant's joint stiffness K only (the controller
# keeps the nominal K: an FE stiffness error it does not know); D stays as printed.
name: payload_stiffness
base:
  scenario: payload              # payload mass below overrides the scenario's 5 kg
  params: paper_as_printed
duration_s: 3.5
parameters:
  # 0.5 kg: about the arm's own mass (scenario payload_light); 5 kg: the paper's FE load.
  # The conventional loop is already unstable at the final pose from ~0.5 kg
  # (tests/test_inprocess_controller.py); the grid brackets where regression stops helping.
  plant.payload.mass_kg: {values: [0.0, 0.5, 1.5, 5.0]}
  structure.stiffness_scale: {values: [0.7, 1.0, 1.3]}
  controller.mode: {values: [conventional, regression]}
metrics:
  # max: over the six joints (joints where a metric is undefined ignored); joint2: the
  # joint the paper's figures show.
  columns:
    steady_error_amplitude_rad: [max, joint2]
    steady_pp_rad: [max, joint2]
    transient_peak_error_rad: [max, joint2]
    settling_time_s: [max]
  # Steady window: default of twin_analysis.metrics, [min(t_m + 1, (t_m + t_end) / 2), t_end]
  # = [2.5, 3.5] s for the 1.5 s motion.
robustness:
  # Reduction of regression vs conventional, 100 (conv - reg) / conv, paired per payload
  # and stiffness scale.
  metric: steady_error_amplitude_rad_max
