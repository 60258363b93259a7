# Controller mode for lightly damped joints (the "paper, self-consistent" set, whose Rayleigh
# damping from xi = 0.01 is ~1000x below the printed D = 0.02 K). BEYOND THE PAPER: the
# paper's law (eqs. 16-24, both modes, identical gains) plus the collocated motor-side
# damping tau -= B_c (thd - qd) of flexible-joint practice (the fast term of a
# singular-perturbation / composite design), which needs the motor velocity (/motor_states).
# Applied after controller.yaml (twin_bringup.scenarios.SET_CONTROLLER_FILES does so for the
# self-consistent set). Chosen by the same closed-loop design as controller.yaml
# (`twin tune --params paper_self_consistent --motor-damping-rates 300,600,1000,1500
#  --gain-margin 1.2 --no-delay-robust`; ws/src/twin_controller/README.md, "Design"):
# pole pattern lambda = 200 rad/s, zeta = 1.5, lambda_i = 2 1/s, B_c = beta J with
# beta = 1000 1/s. Without the term no PID of the grid is stable on that set; with it the
# best margin found is a gain margin of 1.2 (not 1.5), and it does not survive a
# one-period command delay: lockstep only, not the real-time mode.
controller_node:
  ros__parameters:
    controller:
      kp: [41200.0, 41200.0, 41200.0, 41200.0, 41200.0, 41200.0]     # 1/s^2
      kv: [602.0, 602.0, 602.0, 602.0, 602.0, 602.0]                 # 1/s
      ki: [80000.0, 80000.0, 80000.0, 80000.0, 80000.0, 80000.0]     # 1/s^3
      # B_c = 1000 1/s * J (rotor inertias of the structural set) [N m s/rad]
      motor_damping: [0.358532, 0.297787, 0.214511, 0.131235, 0.089153, 0.0070302]
