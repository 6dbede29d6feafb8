"""The metrics.json keys (docs/files.md) and their units (no numba: the shell imports this)."""

METRIC_KEYS = (
    "itae",
    "iae",
    "ise",
    "rmse",
    "max_abs_error",
    "max_ss_error",
    "control_energy",
    "max_abs_tau",
    "tau_variation",
)
METRIC_UNITS = {
    "itae": "rad s^2",
    "iae": "rad s",
    "ise": "rad^2 s",
    "rmse": "rad",
    "max_abs_error": "rad",
    "max_ss_error": "rad",
    "control_energy": "N^2 m^2 s",
    "max_abs_tau": "N m",
    "tau_variation": "N m/s",
}
