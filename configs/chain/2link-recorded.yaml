# Two-link chain tracking a recorded trajectory (2link-recorded.csv) with 2link-pd's controller:
# gravity-compensated motor PD with rigid-model feed-forward
# Links: the planar two-link arm of Spong & Vidyasagar, "Robot Dynamics and Control" (1989),
# Fig. 3-6, as modelled by Corke's Robotics Toolbox (mdl_twolink): links of 1 m, each with a
# 1 kg mass at its far end (com_distance = length, no inertia about the centre of mass),
# here in a vertical plane. That source gives rigid joints: the joint stiffness (100 N m/rad)
# and the motor inertia (0.5 kg m^2) are fjm's choice, the same for both joints.
name: 2link-recorded
description: "Two-link chain, motor PD tracking a recorded trajectory of both joints"
plant:
  kind: chain
  gravity: 9.81
  links:
    - {mass: 1.0, length: 1.0, com_distance: 1.0, inertia: 0.0, stiffness: 100.0, motor_inertia: 0.5}
    - {mass: 1.0, length: 1.0, com_distance: 1.0, inertia: 0.0, stiffness: 100.0, motor_inertia: 0.5}
reference:                # one file, one column per joint: joint i reads column 1 + i
  kind: trajectory
  file: 2link-recorded.csv      # 50 Hz samples, 0-30.5 s, of two smooth sums of sines (synthetic)
simulation:
  dt: 1.0e-4
  duration: 30.0
  steady_state_from: 15.0
  record_every: 10
controller:
  kind: pd
  kp: 100.0               # [N m/rad]
  kd: 20.0                # [N m s/rad]
