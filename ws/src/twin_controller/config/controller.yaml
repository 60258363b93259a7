# Package defaults of the computed-torque PID with regression compensation
# (twin_controller/computed_torque.py, ControllerConfig; paper Sec. 2.3, eqs. (16)-(24)).
# Read by controller_node via `--ros-args --params-file` after the structural set, and by the
# in-process runner and the tests with read_node_params(paths, 'controller_node').
# SI units, arrays in joint order joint1..joint6. The paper gives no numbers for any of
# these: every value is our choice, derived below (details: ws/src/twin_controller/README.md).
controller_node:
  ros__parameters:
    controller:
      # regression: tau = tau_base + alpha_reg tau_reg + G (eq. 24) with adaptation (eq. 23);
      # conventional: the same gains, alpha_reg = 0, no adaptation (the paper's comparison).
      mode: regression
      # Ts of eqs. (17) and (23) [s]; equals the plant's control period (paper: 1 ms).
      control_period_s: 0.001
      # PID gains of eq. (18) on the acceleration level, the same on every joint and in both
      # modes, chosen by the closed-loop design (twin_controller/design.py, `twin tune`;
      # ws/src/twin_controller/README.md, "Design"): the sampled (Ts, zero-order hold) loop of
      # the two-mass plant linearised at 7 poses of the shipped trajectory, with no payload
      # and with 5 kg unknown / known to the controller. Pole pattern of the nominal error
      # dynamics (s + lambda_i)(s^2 + 2 zeta lambda s + lambda^2), lambda = 400 rad/s,
      # zeta = 0.7, lambda_i = 2 1/s: Kv = lambda_i + 2 zeta lambda, Kp = lambda^2 +
      # 2 zeta lambda lambda_i, Ki = lambda_i lambda^2. Of the 144 grid points this one
      # rejects a 10 N m step on joint 2 best (linear peaks 0.016 / 0.032 / 0.059 rad at
      # joints 1-3) while every loop has all modes decaying at >= 1 1/s (max |z| 0.9983), a
      # gain margin >= 2 both ways, stays stable with the command one period late, and needs
      # <= 13.9 N m of the 25 N m limit. The printed D = 0.02 K makes each joint a damper
      # above K/D = 50 rad/s, which is why a link-side loop this stiff is stable at all.
      kp: [161120.0, 161120.0, 161120.0, 161120.0, 161120.0, 161120.0]   # 1/s^2
      kv: [562.0, 562.0, 562.0, 562.0, 562.0, 562.0]                     # 1/s
      ki: [320000.0, 320000.0, 320000.0, 320000.0, 320000.0, 320000.0]   # 1/s^3
      # Flexible-joint term tau -= B_c (thd - qd) [N m s/rad], beyond the paper: 0 here (the
      # paper's law); config/controller_flexible_joint.yaml sets it for lightly damped joints.
      motor_damping: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
      # A point mass at tool0 in the controller's model [kg]: 0 = the payload is unknown to
      # the controller, as in the paper's payload experiment (scenario payload_known sets 5).
      payload_mass_kg: 0.0
      # Diagonal of Gamma (eq. 23) for phi = [qdd_d, ed, e, w1^2 e, w2^2 e, 2 z w1 ed,
      # 2 z w2 ed] (eq. 20). Normalised so that the three copies of e and of ed adapt alike:
      # Gamma = [gM, gD, gP, gP / w1^4, gP / w2^4, gD / (2 z w1)^2, gD / (2 z w2)^2] with
      # w1 = 410.12, w2 = 458.44 rad/s, z = 0.01 (the structural set's modal data) and
      # gM = 10, gD = 10, gP = 3000. The estimates then act on the torque level as an
      # adaptive stiffness (rate 3 gP e^2), an adaptive damping (~ 3 gD e^2 / 2, its sign
      # not guaranteed: the ed e gradient) and an inertia feed-forward (times qdd_d).
      # These adaptation settings were chosen with the earlier lambda = 20 gains
      # (controller_triple_pole_20.yaml: there the wrist diverged at 10 gP and at 10 gD in
      # the disturbance run, so both sit a decade below that) and are kept unchanged.
      gamma: [10.0, 10.0, 3000.0, 1.060418900704397e-07, 6.791899316678718e-08,
              0.14863398141522548, 0.11895289085634135]
      # Gamma_i = s_i Gamma: s_i = nominal inertia (M_ii(q=0) + J_i) / that of joint 2, so
      # that every joint adapts alike on the acceleration level (with one Gamma for all
      # joints, as printed in the paper, joint 6 - 430x lighter than joint 2 - diverges).
      gamma_joint_scale: [0.07266, 1.0, 0.28017, 0.03408, 0.02507, 0.00231]
      # sigma-modification leakage [1/s]: estimates forget in 1/sigma = 1 s; Ts sigma << 1.
      sigma: 1.0
      # Dead zone delta [rad]: no adaptation while |e_i| <= delta. The no-load tracking
      # error (~2e-5 rad) stays inside it, so both modes coincide without load (paper Sec. 4).
      dead_zone_rad: 0.001
      # Weight of tau_reg in eq. (24).
      alpha_reg: 1.0
      # Symmetric motor torque clamp [N m] (reported as saturation in the diagnostics):
      # above every torque a stable run needs (10 N m disturbance on joint 2 plus gravity,
      # 5 kg payload gravity <= 15 N m); it only bounds a misbehaving loop.
      torque_limit_nm: [25.0, 25.0, 25.0, 25.0, 25.0, 25.0]
      # Anti-windup clamp of e_int [rad s]: holding a pose with 5 kg unknown needs up to
      # 0.011 rad s and the 10 N m disturbance up to 0.029 (M_c^-1 [0, 10, 0, 0, 0, 0] / Ki,
      # joint 3 through the coupling of M); with the flexible-joint gains 0.046 and 0.12.
      # The clamp is ~3x the larger need. Plus conditional integration: no integration while
      # saturated in the direction of e.
      integral_limit: [0.5, 0.5, 0.5, 0.5, 0.5, 0.5]
      # M(q) + J: below the joint resonances motor and link move together, so the rigid
      # model of the two-mass joint has the rotor inertia J on the diagonal (Pinocchio
      # armature). false = links only, as in the paper's text.
      rotor_inertia_in_model: true
