# Scenario "disturbance_motor" (interpretation variant of the paper's Sec. 4, Figure 11): the
# 10 N m on joint 2 from t = 2 s acts on the motor side (on the rotor, like the motor torque)
# instead of the link side. The paper says only "a 10 N m disturbance torque at joint 2".
twin_launch:
  ros__parameters:
    launch.scenario: disturbance_motor
    launch.duration_s: 5.0
    launch.disturbance.joint: 2
    launch.disturbance.torque_nm: 10.0
    launch.disturbance.start_s: 2.0
    launch.disturbance.duration_s: .inf
plant_node:
  ros__parameters:
    plant.payload.mass_kg: 0.0
    plant.disturbance_side: motor
