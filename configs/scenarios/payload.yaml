# Scenario overlay: a payload raises the link mass by 50% at t = 10 s (and the link inertia with it).
uncertainty:
  parameters:
    mass:
      steps: [{time: 10.0, change: 0.5}]
    link_inertia:
      steps: [{time: 10.0, change: 0.5}]
