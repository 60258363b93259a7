# Per-joint settings of the plant, the reference and the built-in controller for the
# 7-joint Panda (the package defaults hold 6 values, for the paper's arm). Applied by
# `twin launch --robot panda` after the package defaults, before the scenario.
plant_node:
  ros__parameters:
    plant:
      # Elastic modes up to ~1300 rad/s: classical RK4 (the default Rosenbrock-W would need
      # 60 sub-steps for its accuracy budget), as config/accurate_plant.yaml.
      integrator: rk4
      substeps: 32
      # Franka's "ready" pose; the plant starts at rest in static equilibrium there.
      initial_q_rad: [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]
      brake_damping_nms_per_rad: [1.0, 1.0, 1.0, 1.0, 0.2, 0.2, 0.2]
reference_node:
  ros__parameters:
    reference:
      # ready -> ready + (0.3, 0.2, -0.3, 0.3, 0.3, 0.3, 0.4) rad in 1.5 s, inside the limits.
      waypoints_rad: [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398,
                      0.3, -0.585398, -0.3, -2.056194, 0.3, 1.870796, 1.185398]
      segment_times_s: [1.5]
controller_node:
  ros__parameters:
    controller:
      mode: conventional
      # error dynamics (s + 20)^3, as for the paper's arm; far below the elastic modes
      # (>= 250 rad/s with K = 7000 N m/rad, docs/foxglove.md)
      # (the package defaults are the paper arm's, designed in twin_controller/README.md)
      kp: [1200.0, 1200.0, 1200.0, 1200.0, 1200.0, 1200.0, 1200.0]
      kv: [60.0, 60.0, 60.0, 60.0, 60.0, 60.0, 60.0]
      ki: [8000.0, 8000.0, 8000.0, 8000.0, 8000.0, 8000.0, 8000.0]
      # The flexible-joint term -B_c (thd - qd) (twin_controller README): with D = 1 N m s/rad
      # the elastic modes have damping ratios near 0.02, and without B_c the loop oscillates
      # at the torque limits (measured in-process: |theta - q| up to 0.4 rad); with it the
      # 1.5 s move is tracked within 1e-4 rad.
      motor_damping: [20.0, 20.0, 20.0, 20.0, 8.0, 8.0, 8.0]
      gamma_joint_scale: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
      torque_limit_nm: [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]   # the URDF's effort limits
      integral_limit: [2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0]
