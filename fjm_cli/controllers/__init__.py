"""Controllers as interchangeable parts of the closed loop, one module per kind.

``dispatch`` holds the interface (``control``, ``record``, ``signals``, ``state_size``) and
the registration every kind makes; the kinds:

- ``neural``: the paper's adaptive backstepping, eq. (6)-(39) (``backstepping`` holds its steps);
- ``exact``: the same backstepping with the true model; its errors obey de/dt = A e (eq. 20, 27);
- ``pd``: flatness feed-forward plus motor PD;
- ``model_neural``: nominal-model backstepping with filtered neural residuals;
- ``none``: tau = 0;
- ``plugin``: a user's controller from one Python file, registered when it is loaded.

``chain`` holds the per-joint parts of the n-link chain. This package imports nothing of the
experiment file, the studies or the command line (``tests/test_house.py``).
"""

from fjm_cli.controllers.dispatch import (
    control,
    record,
    register,
    register_plugin,
    signals,
    state_size,
)
from fjm_cli.controllers.exact import (
    EXACT_SIGNALS,
    ExactCtl,
    exact_control,
    exact_law,
    exact_record,
)
from fjm_cli.controllers.model_neural import (
    MODEL_NEURAL_SIGNALS,
    ModelNeuralCtl,
    inertia_rate,
    model_neural_control,
    model_neural_law,
    model_neural_rates,
    model_neural_record,
    model_neural_steps,
)
from fjm_cli.controllers.neural import (
    NEURAL_SIGNALS,
    NeuralCtl,
    lumped_unknowns,
    neural_control,
    neural_joint,
    neural_record,
    neural_record_joint,
)
from fjm_cli.controllers.none import NoCtl, none_control, none_record
from fjm_cli.controllers.pd import PD_SIGNALS, PDCtl, pd_control, pd_law, pd_record

__all__ = [
    "EXACT_SIGNALS", "MODEL_NEURAL_SIGNALS", "NEURAL_SIGNALS", "PD_SIGNALS", "ExactCtl",
    "ModelNeuralCtl", "NeuralCtl", "NoCtl", "PDCtl", "control", "exact_control", "exact_law",
    "exact_record", "inertia_rate", "lumped_unknowns", "model_neural_control",
    "model_neural_law", "model_neural_rates", "model_neural_record", "model_neural_steps",
    "neural_control", "neural_joint", "neural_record", "neural_record_joint", "none_control",
    "none_record", "pd_control", "pd_law", "pd_record", "record", "register",
    "register_plugin", "signals", "state_size",
]  # fmt: skip
