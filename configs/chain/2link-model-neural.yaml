# Two-link chain, model-neural per joint: the nominal rigid-body model of the whole chain
# in the known part (docs/chain.md), filtered Chebyshev residuals, the robust CNN's
# settings (configs/robust/cnn.yaml)
# Links: the planar two-link arm of Spong & Vidyasagar, "Robot Dynamics and Control" (1989),
# Fig. 3-6, as modelled by Corke's Robotics Toolbox (mdl_twolink): links of 1 m, each with a
# 1 kg mass at its far end (com_distance = length, no inertia about the centre of mass),
# here in a vertical plane. That source gives rigid joints: the joint stiffness (100 N m/rad)
# and the motor inertia (0.5 kg m^2) are fjm's choice, the same for both joints.
name: 2link-model-neural
description: "Two-link chain, nominal-model backstepping + filtered CNN residuals per joint"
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
  kind: model-neural
  gains: {k1: 1.75, k2: 1.75, k3: 1.75, k4: 1.75}
  approximator: {kind: chebyshev, order: 3}
  input_scales: [0.5, 0.5, 0.5, 2.0]
  adaptation: {gamma: [250.0, 250.0], sigma: 0.2}
  filter_time: 0.01
  adaptive_inertia: null
