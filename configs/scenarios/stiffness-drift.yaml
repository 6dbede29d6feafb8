# Scenario overlay: the joint stiffness drifts +-30% around its nominal value, period ~12.6 s.
uncertainty:
  parameters:
    stiffness:
      drift: {amplitude: 0.3, frequency: 0.5, phase: 0.0}
