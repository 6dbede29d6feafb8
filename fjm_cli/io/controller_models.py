"""The pydantic models of the controller sections, one per kind (``fjm_cli.io.kinds``
registers each one with its builder and label).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    Field,
    model_validator,
)

from fjm_cli.io.models import (
    Finite,
    NonNegative,
    Positive,
    _Model,
)


class GainsConfig(_Model):
    """Backstepping gains k1..k4 of eq. (7), (12), (19), (26)."""

    k1: Positive = Field(1.75, description="k1 > 0 of eq. (7)")
    k2: Positive = Field(1.75, description="k2 > 0 of eq. (12)")
    k3: Positive = Field(1.75, description="k3 > 0 of eq. (19)")
    k4: Positive = Field(1.75, description="k4 > 0 of eq. (26)")


class ChebyshevConfig(_Model):
    """Chebyshev network, eq. (3)-(4), input the state x, T1(x) = x."""

    kind: Literal["chebyshev"] = Field("chebyshev", description="chebyshev (the default)")
    order: Annotated[int, Field(ge=1, le=30)] = Field(3, description="n, polynomial order")


class RBFConfig(_Model):
    """Gaussian RBF network h_j = exp(-||x - c_j||^2 / (2 b^2)), input the state x (for
    model-neural: the scaled inputs tanh(x_i / s_i))."""

    kind: Literal["rbf"] = Field(description="rbf")
    nodes: Annotated[int, Field(ge=1, le=1000)] = Field(5, description="number of nodes")
    centers: (
        Finite
        | Literal["spread"]
        | list[Annotated[list[Finite], Field(min_length=4, max_length=4)]]
    ) = Field(
        0.0,
        description="one value for every coordinate of every centre, spread (evenly from -1 "
        "to 1, every coordinate alike), or a nodes x 4 list",
    )
    width: Positive = Field(1.5, description="b, the Gaussian width")

    @model_validator(mode="after")
    def _centers_shape(self) -> RBFConfig:
        if isinstance(self.centers, list) and len(self.centers) != self.nodes:
            raise ValueError(f"centers has {len(self.centers)} rows but nodes is {self.nodes}")
        return self


Approximator = Annotated[ChebyshevConfig | RBFConfig, Field(discriminator="kind")]


class AdaptationConfig(_Model):
    """Adaptive laws eq. (33) and (39)."""

    gamma: Annotated[list[Positive], Field(min_length=3, max_length=3)] = Field(
        default_factory=lambda: [250.0, 250.0, 250.0], description="Gamma_1..3"
    )
    leakage: NonNegative = Field(0.1, description="n in eq. (33)")
    eta: Positive = Field(150.0, description="eta in eq. (32), (39)")
    alpha_init: Positive = Field(500.0, description="alpha_hat(0) [1/(kg m^2)]")
    alpha_min: Positive = Field(1.0, description="lower bound of alpha_hat in eq. (39)")
    floor_rate: Finite | None = Field(
        None,
        description="d alpha_hat/dt below alpha_min when e4 tau <= 0; null means 1/eta (paper)",
    )
    frozen: bool = Field(
        False, description="hold W1..W3 at their initial values (the ablation's frozen twin)"
    )

    @model_validator(mode="after")
    def _alpha_init(self) -> AdaptationConfig:
        if self.alpha_init <= self.alpha_min:
            raise ValueError("alpha_init must exceed alpha_min (eq. 39 needs alpha_hat(0) > it)")
        return self


def _default_kind(data: Any, key: str, kind: str) -> Any:
    """A union section written without ``kind`` gets its documented default kind."""
    if isinstance(data, dict) and isinstance(data.get(key), dict) and "kind" not in data[key]:
        return {**data, key: {"kind": kind, **data[key]}}
    return data


class _WithApproximator(_Model):
    @model_validator(mode="before")
    @classmethod
    def _approximator_kind(cls, data: Any) -> Any:
        return _default_kind(data, "approximator", "chebyshev")


class NeuralController(_WithApproximator):
    """The paper's adaptive backstepping with CNN or RBF networks, eq. (6)-(39)."""

    kind: Literal["neural"] = Field("neural", description="neural (the default): the paper's")
    gains: GainsConfig = Field(default_factory=GainsConfig)
    approximator: Approximator = Field(default_factory=ChebyshevConfig)
    adaptation: AdaptationConfig = Field(default_factory=AdaptationConfig)


ControllerConfig = NeuralController  # the name of earlier versions


class ExactController(_Model):
    """The paper's four steps with the true E1, Delta2, E2bar and alpha of the plant section
    (it does not see uncertainty:); de/dt = A e exactly (eq. 20, 27)."""

    kind: Literal["exact"] = Field(description="exact")
    gains: GainsConfig = Field(default_factory=GainsConfig)


class PDController(_Model):
    """Flatness feed-forward plus motor PD: theta_d = q_ld + (D q_ld'' + m g l sin q_ld)/k,
    tau = J theta_d'' - k (q_ld - theta_d) + kp (theta_d - q_r) + kd (theta_d' - dq_r)."""

    kind: Literal["pd"] = Field(description="pd")
    kp: Positive = Field(20.0, description="motor position gain [N m/rad]")
    kd: Positive = Field(2.0, description="motor velocity gain [N m s/rad]")


class ModelNeuralAdaptation(_Model):
    """law tracking: dW/dt = Gamma (phi e / (1 + phi'phi) - sigma W), e = e2 (link) or e4
    (motor). law prediction-error (docs/controllers.md): each network is fitted to its
    filtered residual y by least squares with regularised forgetting,
    dW/dt = -P phif (W' phif - y) / m^2, dP/dt = beta (P - P^2/p0) - P phif phif' P / m^2."""

    law: Literal["tracking", "prediction-error"] = Field(
        "tracking", description="tracking (the default) or prediction-error"
    )
    gamma: Annotated[list[Positive], Field(min_length=2, max_length=2)] = Field(
        default_factory=lambda: [250.0, 250.0],
        description="tracking: Gamma of the link-side and the motor-side network",
    )
    sigma: NonNegative = Field(0.2, description="tracking: sigma-modification")
    bandwidth: Positive = Field(
        20.0, description="prediction-error: lambda of the learning filters [1/s]"
    )
    beta: NonNegative = Field(2.0, description="prediction-error: forgetting rate [1/s]")
    p0: Positive = Field(1000.0, description="prediction-error: P(0) = p0 I and P's bound")
    frozen: bool = Field(
        False, description="hold W1, W2 at their initial values (the ablation's frozen twin)"
    )


class Observer(_Model):
    """Disturbance observer on the networks' remainders: E1 = N1 + lo (x2 - z2o) - Ao,
    Ao' = lo (A + N1 - Ao), the motor side alike (docs/controllers.md)."""

    bandwidth: Positive = Field(20.0, description="lo [1/s]")


class AdaptiveInertia(_Model):
    """tau = J_hat v - k (x1 - x3), dJ_hat/dt = -gain e4 v, projected onto [lower, upper]."""

    gain: Positive = Field(1.0, description="adaptation gain")
    initial: Positive | None = Field(None, description="J_hat(0) [kg m^2]; null means 2 J")
    lower: Positive = Field(0.05, description="lower bound of J_hat [kg m^2]")
    upper: Positive = Field(1.0, description="upper bound of J_hat [kg m^2]")

    @model_validator(mode="after")
    def _bounds(self) -> AdaptiveInertia:
        if not self.lower < self.upper:
            raise ValueError(f"lower ({self.lower}) must be below upper ({self.upper})")
        if self.initial is not None and not self.lower <= self.initial <= self.upper:
            raise ValueError(f"initial ({self.initial}) must lie in [lower, upper]")
        return self


class ModelNeuralController(_WithApproximator):
    """Nominal-model backstepping with filtered neural residuals (docs/controllers.md)."""

    kind: Literal["model-neural"] = Field(description="model-neural")
    gains: GainsConfig = Field(default_factory=GainsConfig)
    approximator: Approximator = Field(default_factory=ChebyshevConfig)
    input_scales: Annotated[list[Positive], Field(min_length=4, max_length=4)] = Field(
        default_factory=lambda: [0.5, 0.5, 0.5, 2.0],
        description="s_i: the networks take tanh(x_i / s_i) [rad, rad/s, rad, rad/s]; "
        "reference inputs use s_0, s_1 for q_ld, q_ld'",
    )
    network_inputs: Literal["state", "reference"] = Field(
        "state",
        description="state (the default): the measured x; reference: q_ld and q_ld' plus "
        "coulomb_terms smooth Coulomb-like terms (single link)",
    )
    coulomb_terms: Annotated[int, Field(ge=0, le=8)] = Field(
        4, description="reference inputs: terms tanh(q_ld' / (v 2.5^j)), j = 0.."
    )
    coulomb_velocity: Positive = Field(0.003, description="reference inputs: v [rad/s]")
    adaptation: ModelNeuralAdaptation = Field(default_factory=ModelNeuralAdaptation)
    filter_time: Positive = Field(0.01, description="time constant of the residual filters [s]")
    adaptive_inertia: AdaptiveInertia | None = Field(
        None, description="adapt the motor inertia (null: use the plant section's J)"
    )
    observer: Observer | None = Field(
        None, description="a disturbance observer on the networks' remainders (single link)"
    )


class NoController(_Model):
    """tau = 0: the free response."""

    kind: Literal["none"] = Field(description="none")


class PluginController(_Model):
    """A user's controller from one Python file (``fjm_cli.controllers.plugin``;
    ``fjm init controller``)."""

    kind: Literal["plugin"] = Field(description="plugin")
    module: str = Field(
        description="the plugin file, relative to the experiment file (stored absolute)"
    )
    params: dict[str, float | int] = Field(
        default_factory=dict, description="values of the parameters the plugin declares"
    )
    sha256: str | None = Field(
        None, description="checksum of the plugin's source, filled in when it is loaded"
    )

    @model_validator(mode="before")
    @classmethod
    def _load(cls, data: Any) -> Any:
        """Load and check the plugin; store its absolute path, its checksum and every
        parameter (defaults filled in)."""
        if not isinstance(data, dict) or not isinstance(data.get("module"), str):
            return data
        from fjm_cli.controllers import plugin

        path = Path(data["module"]).expanduser()
        if not path.is_absolute():
            path = Path.cwd() / path
        path = Path(os.path.normpath(path))
        given = data.get("params") or {}
        if not isinstance(given, dict):
            return data  # the field's own check names it
        pl = plugin.load(path)
        return {**data, "module": str(path), "sha256": pl.sha256,
                "params": pl.param_values(given)}  # fmt: skip
