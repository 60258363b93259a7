# Opt-in overrides: classical RK4 with 32 sub-steps per 1 ms control period (h = 31.25 us),
# the plant's former default and the reference of the integrator study (about 40x more
# accurate than the default Rosenbrock-W at 1 sub-step, about 20x the CPU). Apply after
# plant.yaml (e.g. twin launch --param-file). Study and costs: docs/performance.md.
plant_node:
  ros__parameters:
    plant:
      integrator: rk4
      substeps: 32
