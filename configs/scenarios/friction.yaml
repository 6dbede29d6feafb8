# Scenario overlay: viscous and smooth Coulomb friction, torque -(b v + c tanh(v / v_s)), on the
# link (b 0.002 N m s/rad, c 0.002 N m) and on the motor (b 0.02, c 0.01), v_s = 0.01 rad/s.
uncertainty:
  friction:
    link: {viscous: 0.002, coulomb: 0.002, velocity: 0.01}
    motor: {viscous: 0.02, coulomb: 0.01, velocity: 0.01}
