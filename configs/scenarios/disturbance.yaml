# Scenario overlay: external torques on the link (a 2 rad/s sine, a step at 12 s) and band-limited
# random torque on the motor. Sizes relative to the peak control torque of the nominal run (~0.15 N m).
uncertainty:
  disturbances:
    link:
      sines: [{amplitude: 0.005, frequency: 2.0}]
      steps: [{time: 12.0, value: 0.005}]
    motor:
      random: {std: 0.01, bandwidth: 20.0, seed: 7}
