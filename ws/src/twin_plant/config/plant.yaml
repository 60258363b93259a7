# Package defaults of the flexible-joint plant (twin_plant/plant.py, PlantConfig); read by
# plant_node via `--ros-args --params-file` after the structural set, and by the in-process
# runner and the tests with twin_common.params_file.read_node_params(paths, 'plant_node').
# SI units, radians, arrays in joint order joint1..joint6. Scenarios override these.
plant_node:
  ros__parameters:
    plant:
      # Control period Ts [s]; tau_m and tau_ext are held over it (zero-order hold).
      control_period_s: 0.001
      # Fixed sub-steps per control period (h = Ts / substeps = 1 ms), checked against the
      # linearised plant's spectrum for the chosen integrator (twin_plant/integration.py).
      substeps: 1
      # rosenbrock_w (default): two-stage L-stable ROS2 with the spring-damper Jacobian
      # (twin_plant/rosenbrock.py); the stiff real modes of the printed D are no limit, an
      # oscillation needs omega h <= 0.25. Chosen by the accuracy budget of the integrator
      # study (docs/performance.md): the cheapest method whose closed-loop error stays within
      # max(1 % of the tracking error, 1e-6 rad) on the paper's runs.
      # rk4: classical RK4, |lambda| h <= 2.0 and omega h <= 0.5; the printed D needs at
      # least 29 sub-steps (config/accurate_plant.yaml: 32, the former default, ~40x more
      # accurate). exponential_rk4: the linear part solved exactly, Lawson RK4 on the rest
      # (config/fast_plant.yaml: 2 sub-steps).
      integrator: rosenbrock_w
      # Initial link angles q0 [rad]; the plant starts at rest in static equilibrium,
      # theta0 = q0 + K^-1 G(q0), motor torque G(q0).
      initial_q_rad: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
      # Run length [s], a whole number of periods: ticks k = 0..N-1, N = end_time_s / Ts.
      # 0 = run forever.
      end_time_s: 0.0
      # lockstep: tick k+1 only after the /effort_command stamped t_k (deterministic).
      # realtime: period k starts at the wall-clock deadline t0 + k Ts (sim time follows
      # the wall clock), integrated with the latest valid command; staleness watchdog.
      mode: lockstep
      # realtime: a command older than this (sim time of the tick minus its stamp) [s]
      # puts the plant in the safe mode until a fresh one arrives.
      staleness_s: 0.01
      # realtime: a period that starts more than this after its deadline is late [s];
      # a run with more than 1 % late or safe-mode periods fails (twin launch, exit 4).
      late_tolerance_s: 0.0005
      # Safe mode: brake = zero motor torque + motor-side brake damping (below);
      # hold = holding brake, motor shaft locked (theta' = 0).
      safe_mode: brake
      brake_damping_nms_per_rad: [0.01, 0.01, 0.01, 0.01, 0.01, 0.01]
      # Before tick 0, the plant waits for this many matched subscriptions of
      # /joint_states and /clock and matched publishers of /effort_command (and, when
      # wait_for_start is true, for a call of /start, std_srvs/Trigger), so no tick is lost.
      wait_for_subscribers: 1
      wait_for_clock_subscribers: 0
      wait_for_publishers: 1
      wait_for_start: false
      friction:
        # Link-side joint friction tau_f = B_v qd + c tanh(qd / v_s).
        viscous_nms_per_rad: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        coulomb_nm: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        coulomb_velocity_scale_rad_s: 0.01
      payload:
        # Rigid payload at tool0: mass [kg], COM in tool0 [m], inertia about the COM [kg m^2].
        mass_kg: 0.0
        com_m: [0.0, 0.0, 0.0]
        inertia_diag_kgm2: [0.0, 0.0, 0.0]
      # Constant force at tool0 [N], world axes: a load without mass (payload variant
      # "50 N tip force"); J_tool(q)^T F from the angles at each period start, held.
      tip_force_n: [0.0, 0.0, 0.0]
      # Where the external joint torque (the disturbance) acts: link (joint output, the
      # default) or motor (on the rotor, like the motor torque).
      disturbance_side: link
      # Largest |tau_ext| [N m] a disturbance (scenario or /set_disturbance) may ask for; a
      # larger one is rejected up front (1e6 N m was accepted and then diverged the run).
      # Ten times the paper's 10 N m.
      max_disturbance_nm: 100.0
      divergence:
        # Bounds beyond which the state counts as diverged (PlantDivergenceError, exit 3).
        max_position_rad: 1000.0
        max_velocity_rad_s: 10000.0
      # Run record (JSON: status, ticks, rejected commands, safe periods, divergence) written
      # at exit; empty = none. The launcher sets it to <bag>.logs/plant_run.json.
      run_record_file: ''
