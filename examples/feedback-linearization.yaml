# Input-output feedback linearization with integral action, a plugin
# (examples/controllers/feedback_linearization.py): five poles at s = -lam on the nominal model.
name: feedback-linearization
description: "feedback linearization of the flexible joint, poles at -10, integral action"
controller:
  kind: plugin
  module: controllers/feedback_linearization.py
  params: {lam: 10.0, integral: 1}
