# Elasticity of the Franka Emika Panda's seven joints, for the twin's two-mass joint model
# (twin_description.arm; the URDF beside this file, panda.urdf, from example-robot-data 6.0.0,
# upstream franka_ros/franka_description, Apache-2.0, LICENSE beside it).
# Sources, per key (README.md beside this file):
#   stiffness_nm_per_rad   K = 7000: the URDF's own <dynamics K="7000"> of every arm joint
#   damping_nms_per_rad    D = 1: the URDF's <dynamics D="1">
#   friction_viscous_...   0.003: the URDF's <dynamics damping="0.003">; Coulomb: its friction="0.0"
#   rotor_inertia_kgm2     J: NOT published by Franka Emika; an assumption (README.md): 0.1 kg m^2
#                          for the large drives (joints 1-4), 0.02 kg m^2 for the wrist (5-7)
#   limits                 the URDF's <limit> (Franka's datasheet values), not repeated here
robot: panda
source: >-
  K, D and viscous friction from the <dynamics> tags of example-robot-data 6.0.0
  panda_description/urdf/panda.urdf (franka_description); rotor inertias J assumed
  (0.1 kg m^2 joints 1-4, 0.02 kg m^2 joints 5-7); limits from the URDF
gravity_m_s2: 9.81
joints:
  panda_joint1:
    stiffness_nm_per_rad: 7000.0
    damping_nms_per_rad: 1.0
    rotor_inertia_kgm2: 0.1
    friction_viscous_nms_per_rad: 0.003
    friction_coulomb_nm: 0.0
  panda_joint2:
    stiffness_nm_per_rad: 7000.0
    damping_nms_per_rad: 1.0
    rotor_inertia_kgm2: 0.1
    friction_viscous_nms_per_rad: 0.003
    friction_coulomb_nm: 0.0
  panda_joint3:
    stiffness_nm_per_rad: 7000.0
    damping_nms_per_rad: 1.0
    rotor_inertia_kgm2: 0.1
    friction_viscous_nms_per_rad: 0.003
    friction_coulomb_nm: 0.0
  panda_joint4:
    stiffness_nm_per_rad: 7000.0
    damping_nms_per_rad: 1.0
    rotor_inertia_kgm2: 0.1
    friction_viscous_nms_per_rad: 0.003
    friction_coulomb_nm: 0.0
  panda_joint5:
    stiffness_nm_per_rad: 7000.0
    damping_nms_per_rad: 1.0
    rotor_inertia_kgm2: 0.02
    friction_viscous_nms_per_rad: 0.003
    friction_coulomb_nm: 0.0
  panda_joint6:
    stiffness_nm_per_rad: 7000.0
    damping_nms_per_rad: 1.0
    rotor_inertia_kgm2: 0.02
    friction_viscous_nms_per_rad: 0.003
    friction_coulomb_nm: 0.0
  panda_joint7:
    stiffness_nm_per_rad: 7000.0
    damping_nms_per_rad: 1.0
    rotor_inertia_kgm2: 0.02
    friction_viscous_nms_per_rad: 0.003
    friction_coulomb_nm: 0.0
locked: [panda_finger_joint1, panda_finger_joint2]   # the gripper, held closed (0 m)
