# Chain scenario overlay: no uncertainty (the reference row of `make chain-scenarios`).
uncertainty: {}
