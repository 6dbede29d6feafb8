# Scenario overlay: Gaussian sensor noise on what the controller measures (positions 1e-4 rad,
# velocities 1e-3 rad/s), drawn once per RK4 step.
uncertainty:
  noise:
    std: [1.0e-4, 1.0e-3, 1.0e-4, 1.0e-3]
    seed: 3
