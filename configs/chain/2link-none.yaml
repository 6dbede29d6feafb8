# Two-link chain, no control (tau = 0): the free response, the baseline of every table
# Links: the planar two-link arm of Spong & Vidyasagar, "Robot Dynamics and Control" (1989),
# Fig. 3-6, as modelled by Corke's Robotics Toolbox (mdl_twolink): links of 1 m, each with a
# 1 kg mass at its far end (com_distance = length, no inertia about the centre of mass),
# here in a vertical plane. That source gives rigid joints: the joint stiffness (100 N m/rad)
# and the motor inertia (0.5 kg m^2) are fjm's choice, the same for both joints.
name: 2link-none
description: "Two-link flexible-joint chain, tau = 0"
plant:
  kind: chain
  gravity: 9.81
  links:
    - {mass: 1.0, length: 1.0, com_distance: 1.0, inertia: 0.0, stiffness: 100.0, motor_inertia: 0.5}
    - {mass: 1.0, length: 1.0, com_distance: 1.0, inertia: 0.0, stiffness: 100.0, motor_inertia: 0.5}
reference:                # one per joint: the elbow swings at a different frequency
  - {kind: sine, amplitude: 0.2, frequency: 1.0}
  - {kind: sine, amplitude: 0.2, frequency: 1.5}
simulation:
  dt: 1.0e-4
  duration: 30.0
  steady_state_from: 15.0
  record_every: 10
controller:
  kind: none
