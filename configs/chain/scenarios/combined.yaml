# Chain scenario overlay: the payload, the stiffness drift and the disturbances together.
uncertainty:
  parameters:
    stiffness:
      drift: {amplitude: 0.3, frequency: 0.5}
  links:
    - disturbances:
        link: {sines: [{amplitude: 0.5, frequency: 2.0}]}
    - parameters:
        mass:
          steps: [{time: 10.0, change: 0.5}]
      disturbances:
        link: {sines: [{amplitude: 0.2, frequency: 3.0}]}
        motor: {random: {std: 0.2, bandwidth: 20.0, seed: 7}}
