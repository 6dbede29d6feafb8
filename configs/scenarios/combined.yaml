# Scenario overlay: all of the above at once.
uncertainty:
  parameters:
    stiffness:
      drift: {amplitude: 0.3, frequency: 0.5}
    mass:
      steps: [{time: 10.0, change: 0.5}]
  disturbances:
    link:
      sines: [{amplitude: 0.005, frequency: 2.0}]
    motor:
      random: {std: 0.01, bandwidth: 20.0, seed: 7}
  noise:
    std: [1.0e-4, 1.0e-3, 1.0e-4, 1.0e-3]
    seed: 3
  actuator:
    max_torque: 0.1
