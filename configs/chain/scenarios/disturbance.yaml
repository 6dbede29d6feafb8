# Chain scenario overlay: torques on each joint's link and motor equations, sized against the
# arm's gravity torques (up to 29 N m at the shoulder): a 0.5 N m sine on the shoulder's link, a
# 0.2 N m sine and band-limited random torque (0.2 N m) on the elbow.
uncertainty:
  links:
    - disturbances:
        link: {sines: [{amplitude: 0.5, frequency: 2.0}]}
    - disturbances:
        link: {sines: [{amplitude: 0.2, frequency: 3.0}]}
        motor: {random: {std: 0.2, bandwidth: 20.0, seed: 7}}
