# Scenario "payload_known" (interpretation variant of the paper's payload, Figs. 8-10): the
# 5 kg point mass at tool0, and the controller's model knows it (M, C, G include it). The
# paper's payload case reads as unknown to the controller (scenario "payload").
twin_launch:
  ros__parameters:
    launch.scenario: payload_known
    launch.duration_s: 5.0
plant_node:
  ros__parameters:
    plant.payload.mass_kg: 5.0
controller_node:
  ros__parameters:
    controller.payload_mass_kg: 5.0
