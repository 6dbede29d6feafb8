# Scenario overlay: the nominal plant (no uncertainty). Use with --overlay, e.g.
#   fjm compare configs/paper/cnn.yaml configs/paper/rbf.yaml --overlay configs/scenarios/nominal.yaml
uncertainty: {}
