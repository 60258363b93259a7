# Named alternative: the PID gains shipped before the closed-loop design (a critically
# damped triple pole of the nominal error dynamics at s = -lambda, lambda = 20 rad/s:
# Kv = 3 lambda, Kp = 3 lambda^2, Ki = lambda^3). Apply after controller.yaml, e.g.
# `twin launch --param-file ws/src/twin_controller/config/controller_triple_pole_20.yaml`.
# With them the 5 kg payload is lost in both modes and the 10 N m disturbance moves joint 2
# by +-0.16 ... 0.69 rad (docs/experiment_report.md of commit 5bfc72b); the closed-loop
# analysis shows why (ws/src/twin_controller/README.md, "Design"): with the payload unknown
# to the controller the loop is unstable at every pose (max |z| 1.02 at the final pose).
controller_node:
  ros__parameters:
    controller:
      kp: [1200.0, 1200.0, 1200.0, 1200.0, 1200.0, 1200.0]   # 1/s^2
      kv: [60.0, 60.0, 60.0, 60.0, 60.0, 60.0]               # 1/s
      ki: [8000.0, 8000.0, 8000.0, 8000.0, 8000.0, 8000.0]   # 1/s^3
      integral_limit: [2.0, 2.0, 2.0, 2.0, 2.0, 2.0]         # rad s
