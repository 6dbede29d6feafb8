# Chain scenario overlay: a payload on the last link, +50 % of its mass at 10 s (the arm holds
# 0.5 kg more at its tip from then on).
uncertainty:
  links:
    - {}
    - parameters:
        mass:
          steps: [{time: 10.0, change: 0.5}]
