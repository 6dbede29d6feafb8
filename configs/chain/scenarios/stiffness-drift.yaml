# Chain scenario overlay: every joint's stiffness drifts by +-30 % at 0.5 rad/s.
uncertainty:
  parameters:
    stiffness:
      drift: {amplitude: 0.3, frequency: 0.5}
