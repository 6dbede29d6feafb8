# Scenario overlay: the actuator saturates at 0.1 N m and slews at most 2 N m/s.
uncertainty:
  actuator:
    max_torque: 0.1
    max_rate: 2.0
