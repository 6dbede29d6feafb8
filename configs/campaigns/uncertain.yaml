# A space of uncertainties for `fjm campaign --space campaigns/uncertain` (make campaign):
# each draw is a payload, a stiffness drift, constant inertia errors, a link disturbance and a
# reference, drawn together; every controller of a campaign sees the same draws.
name: uncertain
description: "Payload, stiffness drift, inertia errors, link disturbance and reference, drawn per run"
overlay:
  uncertainty:
    parameters:
      stiffness: {drift: {amplitude: 0.0, frequency: 0.5}}
      mass: {steps: [{time: 10.0, change: 0.0}]}
      motor_inertia: {steps: [{time: 0.0, change: 0.0}]}
      link_inertia: {steps: [{time: 0.0, change: 0.0}]}
    disturbances:
      link: {sines: [{amplitude: 0.0, frequency: 2.0}]}
distributions:
  uncertainty.parameters.stiffness.drift.amplitude: uniform(0.0, 0.3)
  uncertainty.parameters.stiffness.drift.frequency: lognormal(-0.7, 0.5, low=0.1, high=2.0)
  uncertainty.parameters.mass.steps.0.change: uniform(0.0, 0.5)
  uncertainty.parameters.motor_inertia.steps.0.change: normal(0.0, 0.1, low=-0.3, high=0.3)
  uncertainty.parameters.link_inertia.steps.0.change: normal(0.0, 0.1, low=-0.3, high=0.3)
  uncertainty.disturbances.link.sines.0.amplitude: uniform(0.0, 0.005)
  uncertainty.disturbances.link.sines.0.frequency: uniform(0.5, 3.0)
  reference.amplitude: uniform(0.1, 0.3)
