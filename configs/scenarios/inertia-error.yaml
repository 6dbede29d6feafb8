# Scenario overlay: the model's inertias are wrong from the start: the motor's J is 40% larger
# and the link's D 30% smaller than the nominal values the controllers use.
uncertainty:
  parameters:
    motor_inertia:
      steps: [{time: 0.0, change: 0.4}]
    link_inertia:
      steps: [{time: 0.0, change: -0.3}]
