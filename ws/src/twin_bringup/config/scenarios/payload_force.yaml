# Scenario "payload_force" (interpretation variant of the paper's payload, Figs. 8-10): the FE
# load case's 50 N at the end effector as a pure force (world -z, no mass, no inertia) instead
# of a 5 kg point mass; unknown to the controller.
twin_launch:
  ros__parameters:
    launch.scenario: payload_force
    launch.duration_s: 5.0
plant_node:
  ros__parameters:
    plant.payload.mass_kg: 0.0
    plant.tip_force_n: [0.0, 0.0, -50.0]
