# The motor PD as a plugin: the same metrics as configs/baselines/pd.yaml, to the last bit.
name: pd-plugin
description: "the motor PD of kind pd, written as a plugin (examples/controllers/pd.py)"
plant:
  link_inertia: 1.35e-3
  motor_inertia: 0.216
  mass: 0.2
  com_distance: 0.02
  gravity: 9.8
  stiffness: 7.47
  initial_state: [0.0, 0.0, 0.0, 0.0]
reference:
  kind: sine
  amplitude: 0.2
  frequency: 1.0
simulation:
  dt: 1.0e-4
  duration: 30.0
  steady_state_from: 15.0
  record_every: 10
controller:
  kind: plugin
  module: controllers/pd.py   # relative to this file
  params: {kp: 20.0, kd: 2.0}
