# Structural parameter set "paper, as printed".
# Source: Wen et al., Appl. Sci. 2026, 16, 2088: Table 1 (lengths, masses,
# COM), Table 2 (material), Table 3 (reaction torques, rotation angles), Table 4 (principal
# inertias), Sec. 3.1.1 (K), Sec. 3.1.2 (J), Sec. 3.1.3 (omega1, omega2), Sec. 3.1.4 (xi,
# alpha, beta, D). Values exactly as printed, including the inconsistent ones
# (docs/MODEL.md and docs/paper_consistency.md; fe_params reports them).
# Read by plant, controller and reference nodes via `--ros-args --params-file`.
/**:
  ros__parameters:
    parameter_set: paper_as_printed
    source: 'Wen et al. 2026 (Appl. Sci. 16, 2088), Tables 1-4 and Sec. 3.1, as printed'
    joint_names: [joint1, joint2, joint3, joint4, joint5, joint6]
    gravity_m_s2: 9.81
    # Kinematic assumptions (Figure 1 of the paper is unavailable), see
    # twin_description/robot_description.py: links stacked along their local +z by link.length_m,
    # joint axes in the parent frame as below, COM and principal inertias in the link frame.
    kinematics:
      joint_axes: ['z', 'y', 'y', 'y', 'x', 'z']
    link:
      length_m: [0.059, 0.108, 0.108, 0.038, 0.038, 0.020]
      mass_kg: [0.117, 0.141, 0.156, 0.062, 0.094, 0.034]
      com_x_m: [-3.324e-5, 5.400e-4, 5.400e-4, 6.868e-3, 5.535e-3, 0.0]
      com_y_m: [4.068e-2, -3.090e-2, -3.090e-2, -2.739e-2, 3.330e-2, 6.904e-3]
      com_z_m: [8.287e-3, 5.121e-2, 5.121e-2, 5.487e-6, -1.254e-7, 0.0]
      # Table 4 principal components Ip1, Ip2, Ip3, taken along the link frame's x, y, z.
      inertia_xx_kgm2: [1.374e-4, 1.586e-4, 1.403e-4, 8.117e-5, 1.059e-4, 7.002e-5]
      inertia_yy_kgm2: [9.108e-5, 8.198e-5, 8.398e-5, 2.599e-5, 6.436e-5, 1.147e-5]
      inertia_zz_kgm2: [3.826e-5, 3.827e-5, 3.826e-5, 4.026e-5, 3.812e-5, 3.005e-5]
    joint:
      # Sec. 3.1.1: K = diag(...)  [N m / rad]
      stiffness_nm_per_rad: [131.179, 85.63, 85.60, 85.79, 51.61, 16.00]
      # Sec. 3.1.4: D = diag(...)  [N m s / rad]
      damping_nms_per_rad: [2.62, 1.71, 1.71, 1.72, 1.03, 0.32]
      # Sec. 3.1.2: equivalent inertia J, used as the motor-side (rotor) inertia [kg m^2]
      rotor_inertia_kgm2: [3.58532e-4, 2.97787e-4, 2.14511e-4, 1.31235e-4, 0.89153e-4, 0.070302e-4]
    modal:
      # Sec. 3.1.3 / 3.1.4: first two circular natural frequencies and their damping ratios
      omega_rad_s: [410.12, 458.44]
      damping_ratio: [0.01, 0.01]
    rayleigh:
      alpha_per_s: 2.60e-13
      beta_s: 1.9997e-2
    fe:
      # Table 3: reaction torque under prescribed rotation, 50 N down at the end effector
      reaction_torque_nm: [68.684, 44.84, 44.826, 44.902, 27.02, 18.378]
      rotation_angle_rad: [0.5, 1.0, -0.8, 0.6, 0.3, -0.5]
      tip_load_n: 50.0
      # Table 2: aluminium alloy
      material:
        density_kg_m3: 2770.0
        youngs_modulus_pa: 7.16e+10
        poisson_ratio: 0.33
        tensile_strength_pa: 3.1e+8
        yield_strength_pa: 2.8e+8
