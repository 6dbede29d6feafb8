"""Experiment files: pydantic models of the DESIGN.md contract, loading and ``--set`` overrides.

This is the validation edge. Everything here is converted to plain tuples and arrays (see
``fjm_cli.simulation.build``) before the numerical core sees it.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import os
import re
import types
import typing
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from fjm_cli.metric_names import METRIC_KEYS


class ExperimentError(ValueError):
    """Invalid experiment input; the message names the file, the field path and the reason."""


# ---------------------------------------------------------------------------------------- YAML
MAX_FILE_BYTES = 1 << 20  # an experiment or overlay file is at most 1 MiB
MAX_NODES = 100_000  # YAML nodes after expanding aliases (a 1 KB alias bomb expands to 1e9)
MAX_DEPTH = 64  # nesting of mappings and sequences

_INT, _FLOAT = "tag:yaml.org,2002:int", "tag:yaml.org,2002:float"
_TIMESTAMP = "tag:yaml.org,2002:timestamp"
_SEXAGESIMAL = "tag:fjm,2026:sexagesimal"


class _Loader(yaml.SafeLoader):
    """SafeLoader with YAML 1.2 numbers (1e-4 is a float; 1:30 is refused, not 90) and no
    implicit dates (2026-12-16 is text) that refuses duplicate keys instead of keeping the
    last one."""

    yaml_implicit_resolvers: typing.ClassVar = {
        first: [(tag, rx) for tag, rx in resolvers if tag not in (_INT, _FLOAT, _TIMESTAMP)]
        for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
    }

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        if isinstance(node, yaml.MappingNode):
            self.flatten_mapping(node)
            seen: set[Any] = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=deep)
                try:
                    dup = key in seen
                    seen.add(key)
                except TypeError:
                    continue  # unhashable keys are refused by the constructor itself
                if dup:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {str(key)[:40]!r}", key_node.start_mark
                    )
        return super().construct_mapping(node, deep)


def _refuse_sexagesimal(loader: _Loader, node: yaml.Node) -> Any:
    raise yaml.constructor.ConstructorError(
        None,
        None,
        f"{node.value!r} is a YAML 1.1 base-60 number; write the value in plain decimal "
        "(or quote it if it is text)",
        node.start_mark,
    )


_Loader.add_implicit_resolver(
    _INT,
    re.compile(r"^(?:[-+]?(?:0|[1-9][0-9_]*)|[-+]?0x[0-9a-fA-F_]+|[-+]?0o[0-7_]+)$"),
    list("-+0123456789"),
)
_Loader.add_implicit_resolver(
    _FLOAT,
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |[-+]?\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)
_Loader.add_implicit_resolver(
    _SEXAGESIMAL,
    re.compile(r"^[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+(?:\.[0-9_]*)?$"),
    list("-+0123456789"),
)
_Loader.add_constructor(_SEXAGESIMAL, _refuse_sexagesimal)


class YAMLTooLarge(yaml.YAMLError):
    """Input that would expand beyond MAX_NODES or nest deeper than MAX_DEPTH, or that PyYAML
    cannot construct."""

    def __init__(self, problem: str, mark: Any = None) -> None:
        super().__init__(problem)
        self.problem, self.problem_mark = problem, mark


def _check_size(text: str) -> None:
    """Walk the event stream (not recursive, nothing built) and refuse input whose nodes,
    counting every alias expansion, exceed MAX_NODES, or that nests deeper than MAX_DEPTH."""
    sizes: dict[str, int] = {}  # expanded size of each anchored node
    stack: list[list[Any]] = []  # [anchor, expanded size so far] per open collection
    total = 0
    for ev in yaml.parse(text, Loader=_Loader):
        grow = 0
        if isinstance(ev, yaml.AliasEvent):
            grow = sizes.get(ev.anchor, 1)
        elif isinstance(ev, yaml.ScalarEvent):
            grow = 1
            if ev.anchor:
                sizes[ev.anchor] = 1
        elif isinstance(ev, yaml.MappingStartEvent | yaml.SequenceStartEvent):
            if len(stack) >= MAX_DEPTH:
                raise YAMLTooLarge(f"nested deeper than {MAX_DEPTH} levels", ev.start_mark)
            total += 1
            stack.append([ev.anchor, 1])
        elif isinstance(ev, yaml.MappingEndEvent | yaml.SequenceEndEvent):
            anchor, n = stack.pop()
            if anchor:
                sizes[anchor] = n
            if stack:
                stack[-1][1] += n
        if grow:
            total += grow
            if stack:
                stack[-1][1] += grow
        if total > MAX_NODES:
            raise YAMLTooLarge(
                f"expands to more than {MAX_NODES} values (aliases counted as expanded)",
                getattr(ev, "start_mark", None),
            )


def load_yaml(text: str) -> Any:
    """Parse YAML safely: size-checked first, then a SafeLoader subclass (no arbitrary objects)."""
    _check_size(text)
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.YAMLError:
        raise
    except (ValueError, TypeError, AttributeError, OverflowError, IndexError) as err:
        # PyYAML's own constructors fail this way on tagged junk (!!timestamp foo, !!float x)
        raise YAMLTooLarge(f"a value cannot be read ({type(err).__name__})") from None


class _Dumper(yaml.SafeDumper):
    """SafeDumper that knows _Loader's numbers: a string that _Loader would read as a number
    (``1e5``, ``0o17``) is quoted, so every file fjm writes reads back to the same data."""

    yaml_implicit_resolvers: typing.ClassVar = {
        k: [
            *_Loader.yaml_implicit_resolvers.get(k, []),
            *yaml.SafeDumper.yaml_implicit_resolvers.get(k, []),
        ]
        for k in {*_Loader.yaml_implicit_resolvers, *yaml.SafeDumper.yaml_implicit_resolvers}
    }  # what either reads as other than text is quoted (1e5, 0o17 and YAML 1.1's 2026-12-16)


def dump_yaml(data: Any) -> str:
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=None)


# -------------------------------------------------------------------------------------- models
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class PlantConfig(_Model):
    """Single-link flexible joint, eq. (1). Defaults are Liu's chap6_5 values (notes.md)."""

    kind: Literal["single-link"] = Field("single-link", description="single-link (the default)")
    link_inertia: Positive = Field(1.35e-3, description="D, link inertia [kg m^2]")
    motor_inertia: Positive = Field(0.216, description="J, motor inertia [kg m^2]")
    mass: Positive = Field(0.2, description="m, link mass [kg]")
    com_distance: Positive = Field(0.02, description="l, centre-of-mass distance [m]")
    gravity: Positive = Field(9.8, description="g, gravity [m/s^2]")
    stiffness: Positive = Field(7.47, description="k, joint stiffness [N m/rad]")
    initial_state: Annotated[list[Finite], Field(min_length=4, max_length=4)] = Field(
        default_factory=lambda: [0.0, 0.0, 0.0, 0.0],
        description="x(0) = [q_l, dq_l, q_r, dq_r] [rad, rad/s, rad, rad/s]",
    )


MAX_LINKS = 8


class LinkConfig(_Model):
    """One link of a chain and its joint (plant.kind: chain)."""

    mass: Positive = Field(description="m_i [kg]")
    length: Positive = Field(description="l_i, joint i to joint i+1 [m]")
    com_distance: NonNegative = Field(description="c_i, joint i to the centre of mass [m]")
    inertia: NonNegative = Field(description="I_i, about the centre of mass [kg m^2]")
    stiffness: Positive = Field(description="k_i, joint spring [N m/rad]")
    motor_inertia: Positive = Field(description="J_i [kg m^2]")
    initial_state: Annotated[list[Finite], Field(min_length=4, max_length=4)] = Field(
        default_factory=lambda: [0.0, 0.0, 0.0, 0.0],
        description="[q_i, dq_i, theta_i, dtheta_i] of joint i at t = 0 [rad, rad/s, rad, rad/s]",
    )

    @model_validator(mode="after")
    def _com_on_link(self) -> LinkConfig:
        if self.com_distance > self.length:
            raise ValueError(
                f"com_distance ({self.com_distance}) is longer than the length ({self.length})"
            )
        if self.com_distance == 0.0 and self.inertia == 0.0:
            raise ValueError("a link with com_distance 0 needs a positive inertia")
        return self


class ChainPlantConfig(_Model):
    """Planar n-link flexible-joint chain in a vertical plane (README, "The chain")."""

    kind: Literal["chain"] = Field(description="chain")
    gravity: Positive = Field(9.81, description="g [m/s^2]")
    links: Annotated[list[LinkConfig], Field(min_length=1, max_length=MAX_LINKS)] = Field(
        description="the links from the base out (list items; --set plant.links.0.mass=...)"
    )


Plant = Annotated[PlantConfig | ChainPlantConfig, Field(discriminator="kind")]


class SineReference(_Model):
    """q_ld = amplitude sin(frequency t + phase) + offset."""

    kind: Literal["sine"] = Field("sine", description="sine (the default)")
    amplitude: Finite = Field(0.2, description="[rad]")
    frequency: Positive = Field(1.0, description="[rad/s]")
    phase: Finite = Field(0.0, description="[rad]")
    offset: Finite = Field(0.0, description="[rad]")


class SineTerm(_Model):
    amplitude: Finite = Field(description="[rad]")
    frequency: Positive = Field(description="[rad/s]")
    phase: Finite = Field(0.0, description="[rad]")


class MultisineReference(_Model):
    """q_ld = offset + sum of sine terms (a richer, still smooth, excitation)."""

    kind: Literal["multisine"] = Field(description="multisine")
    terms: Annotated[list[SineTerm], Field(min_length=1)] = Field(
        description="list of {amplitude, frequency, phase} terms"
    )
    offset: Finite = Field(0.0, description="[rad]")


Reference = Annotated[SineReference | MultisineReference, Field(discriminator="kind")]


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
    """dW/dt = Gamma (phi e / (1 + phi'phi) - sigma W), e = e2 (link) or e4 (motor)."""

    gamma: Annotated[list[Positive], Field(min_length=2, max_length=2)] = Field(
        default_factory=lambda: [250.0, 250.0],
        description="Gamma of the link-side and the motor-side network",
    )
    sigma: NonNegative = Field(0.2, description="sigma-modification")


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
    """Nominal-model backstepping with filtered neural residuals (README, model-neural)."""

    kind: Literal["model-neural"] = Field(description="model-neural")
    gains: GainsConfig = Field(default_factory=GainsConfig)
    approximator: Approximator = Field(default_factory=ChebyshevConfig)
    input_scales: Annotated[list[Positive], Field(min_length=4, max_length=4)] = Field(
        default_factory=lambda: [0.5, 0.5, 0.5, 2.0],
        description="s_i: the networks take tanh(x_i / s_i) [rad, rad/s, rad, rad/s]",
    )
    adaptation: ModelNeuralAdaptation = Field(default_factory=ModelNeuralAdaptation)
    filter_time: Positive = Field(0.01, description="time constant of the residual filters [s]")
    adaptive_inertia: AdaptiveInertia | None = Field(
        None, description="adapt the motor inertia (null: use the plant section's J)"
    )


class NoController(_Model):
    """tau = 0: the free response."""

    kind: Literal["none"] = Field(description="none")


class PluginController(_Model):
    """A user's controller from one Python file (``fjm_cli.plugin``; ``fjm init controller``)."""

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
        from fjm_cli import plugin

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


Controller = Annotated[
    NeuralController
    | ExactController
    | PDController
    | ModelNeuralController
    | NoController
    | PluginController,
    Field(discriminator="kind"),
]
CONTROLLER_KINDS = {
    "neural": NeuralController,
    "exact": ExactController,
    "pd": PDController,
    "model-neural": ModelNeuralController,
    "none": NoController,
    "plugin": PluginController,
}


class SimulationConfig(_Model):
    dt: Positive = Field(1.0e-4, description="fixed RK4 step [s]")
    duration: Positive = Field(30.0, description="horizon [s]")
    steady_state_from: NonNegative = Field(15.0, description="start of max_ss_error window [s]")
    record_every: Annotated[int, Field(ge=1, le=2_000_000_000)] = Field(
        10, description="keep every N-th step"
    )
    divergence_bound: Positive = Field(
        1.0e6, description="a closed-loop state beyond this magnitude counts as diverged"
    )

    @model_validator(mode="after")
    def _horizon(self) -> SimulationConfig:
        if self.duration <= self.dt:
            raise ValueError(f"duration ({self.duration}) must exceed dt ({self.dt})")
        if self.steady_state_from >= self.duration:
            raise ValueError(
                f"steady_state_from ({self.steady_state_from}) must be less than "
                f"duration ({self.duration})"
            )
        n = self.duration / self.dt
        if not n <= 2e9:  # also inf: 1e308 / 1e-4
            raise ValueError("too many steps (duration / dt > 2e9)")
        if abs(n - round(n)) > 1e-6 * max(1.0, n):
            raise ValueError(f"duration ({self.duration}) must be a whole number of dt steps")
        if round(n) > 2_000_000_000:
            raise ValueError("too many steps (duration / dt > 2e9)")
        return self

    @property
    def n_steps(self) -> int:
        return round(self.duration / self.dt)


# ------------------------------------------------------------------------------- uncertainty
class Drift(_Model):
    """Relative sinusoidal drift: p(t) = p0 (1 + amplitude sin(frequency t + phase) + ...)."""

    amplitude: Finite = Field(description="relative amplitude, e.g. 0.3 for +-30%")
    frequency: Positive = Field(1.0, description="[rad/s]")
    phase: Finite = Field(0.0, description="[rad]")


class ParamStep(_Model):
    """Relative step at a time: p0 change is added from that step boundary on."""

    time: NonNegative = Field(description="[s]")
    change: Finite = Field(description="relative change, e.g. 0.5 for +50%")


class Ramp(_Model):
    """Relative change growing linearly from start to stop, then held."""

    start: NonNegative = Field(description="[s]")
    stop: NonNegative = Field(description="[s]")
    change: Finite = Field(description="relative change reached at stop")

    @model_validator(mode="after")
    def _order(self) -> Ramp:
        if not self.stop > self.start:
            raise ValueError(f"stop ({self.stop}) must exceed start ({self.start})")
        return self


class ParameterVariation(_Model):
    """Time variation of one plant parameter; drift, steps and ramps add up."""

    drift: Drift | None = None
    steps: list[ParamStep] = Field(default_factory=list)
    ramps: list[Ramp] = Field(default_factory=list)

    def worst_low(self) -> float:
        """Lower bound of 1 + sum of the relative terms over all time."""
        low = 1.0 - (abs(self.drift.amplitude) if self.drift else 0.0)
        low += sum(min(0.0, s.change) for s in self.steps)
        low += sum(min(0.0, r.change) for r in self.ramps)
        return low


class ParameterUncertainty(_Model):
    """Which plant parameters vary in time (relative to the plant section's values). For a
    chain these act on every link; ``uncertainty.links`` holds the terms of one link."""

    link_inertia: ParameterVariation | None = Field(None, description="single link only")
    motor_inertia: ParameterVariation | None = None
    mass: ParameterVariation | None = None
    com_distance: ParameterVariation | None = None
    stiffness: ParameterVariation | None = None
    inertia: ParameterVariation | None = Field(None, description="chain only")
    length: ParameterVariation | None = Field(None, description="chain only")


class SineTorque(_Model):
    amplitude: Finite = Field(description="[N m]")
    frequency: Positive = Field(description="[rad/s]")
    phase: Finite = Field(0.0, description="[rad]")


class StepTorque(_Model):
    time: NonNegative = Field(description="[s]")
    value: Finite = Field(description="[N m], added from that step boundary on")


class RandomTorque(_Model):
    """Band-limited Gaussian torque: white noise through a first-order low-pass, sampled once
    per RK4 step and held over it; stationary standard deviation ``std``."""

    std: NonNegative = Field(description="[N m]")
    bandwidth: Positive = Field(10.0, description="low-pass corner [rad/s]")
    seed: Annotated[int, Field(ge=0, le=2**63 - 1)] = Field(
        0, description="seed of the random sequence"
    )


class Disturbance(_Model):
    """External torque on one equation of (1): sines, steps and random add up."""

    sines: list[SineTorque] = Field(default_factory=list)
    steps: list[StepTorque] = Field(default_factory=list)
    random: RandomTorque | None = None


class Disturbances(_Model):
    link: Disturbance | None = None
    motor: Disturbance | None = None


class Noise(_Model):
    """Gaussian noise on the states the controller sees, sampled once per step."""

    std: Annotated[list[NonNegative], Field(min_length=4, max_length=4 * MAX_LINKS)] = Field(
        description="per state [rad, rad/s, rad, rad/s]; a chain takes 4 (every joint) or 4n"
    )
    seed: Annotated[int, Field(ge=0, le=2**63 - 1)] = Field(0, description="seed of the noise")


PerJoint = Positive | Annotated[list[Positive], Field(min_length=1, max_length=MAX_LINKS)]


class Actuator(_Model):
    max_torque: PerJoint | None = Field(
        None, description="saturation |tau| <= this [N m]; a chain takes one or one per joint"
    )
    max_rate: PerJoint | None = Field(
        None, description="rate limit |dtau/dt| <= this [N m/s]; per joint as max_torque"
    )


class LinkUncertainty(_Model):
    """What acts on one link of a chain (item i of ``uncertainty.links``) beyond the terms
    that act on every link."""

    parameters: ParameterUncertainty = Field(default_factory=ParameterUncertainty)
    disturbances: Disturbances = Field(default_factory=Disturbances)


class Uncertainty(_Model):
    """What the controller does not know: it acts on the plant alone. Absent means nominal."""

    parameters: ParameterUncertainty = Field(default_factory=ParameterUncertainty)
    disturbances: Disturbances = Field(default_factory=Disturbances)
    noise: Noise | None = None
    actuator: Actuator | None = None
    links: Annotated[list[LinkUncertainty], Field(max_length=MAX_LINKS)] | None = Field(
        None, description="chain only: one item per link, its own parameter terms and torques"
    )


MetricName = Literal[METRIC_KEYS]  # type: ignore[valid-type]


class Experiment(_Model):
    """One experiment: plant, reference, controller and simulation settings."""

    name: Annotated[str, Field(min_length=1, max_length=80, pattern=r"^[A-Za-z0-9_.+-]+$")] = Field(
        "experiment", description="names output folders; letters, digits, _ . + -"
    )
    description: str = Field("", description="free text")
    plant: Plant = Field(default_factory=PlantConfig)
    reference: Reference | Annotated[list[Reference], Field(min_length=1)] = Field(
        default_factory=SineReference,
        description="q_ld; for a chain one per joint (a list) or one for every joint",
    )
    controller: Controller = Field(default_factory=NeuralController)
    simulation: SimulationConfig = Field(default_factory=SimulationConfig)
    uncertainty: Uncertainty = Field(default_factory=Uncertainty)
    reported: dict[MetricName, Finite] = Field(
        default_factory=dict,
        description="published values of metrics for this experiment, shown beside ours",
    )

    @model_validator(mode="before")
    @classmethod
    def _reference_kind(cls, data: Any) -> Any:
        data = _default_kind(data, "plant", "single-link")
        if isinstance(data, dict) and isinstance(data.get("reference"), list):
            refs = [
                {"kind": "sine", **r} if isinstance(r, dict) and "kind" not in r else r
                for r in data["reference"]
            ]
            data = {**data, "reference": refs}
        return _default_kind(_default_kind(data, "reference", "sine"), "controller", "neural")

    @property
    def is_chain(self) -> bool:
        return isinstance(self.plant, ChainPlantConfig)

    @property
    def n_joints(self) -> int:
        return len(self.plant.links) if isinstance(self.plant, ChainPlantConfig) else 1

    def references(self) -> list[SineReference | MultisineReference]:
        """One reference per joint."""
        r = self.reference
        return list(r) if isinstance(r, list) else [r] * self.n_joints

    @model_validator(mode="after")
    def _fits_the_plant(self) -> Experiment:
        n, chain = self.n_joints, self.is_chain
        what = f"plant.kind {self.plant.kind}"
        if isinstance(self.reference, list) and len(self.reference) != (n if chain else -1):
            raise ValueError(
                f"reference: a list of {len(self.reference)} references for {n} links "
                "(a chain takes one per joint, or one mapping for every joint)"
                if chain
                else "reference: a list of references is for plant.kind chain"
            )
        from fjm_cli import kinds

        if chain and kinds.get(self.controller.kind).build_chain is None:
            on_chain = ", ".join(k for k, v in kinds.KINDS.items() if v.build_chain is not None)
            why = (
                "plugins are single-link only for now; " if self.controller.kind == "plugin" else ""
            )
            raise ValueError(
                f"controller.kind {self.controller.kind} is not available for plant.kind chain "
                f"({why}use {on_chain})"
            )
        unc = self.uncertainty
        sections = [("uncertainty.parameters", unc.parameters)]
        if unc.links is not None:
            if not chain:
                raise ValueError("uncertainty.links is for plant.kind chain")
            if len(unc.links) != n:
                raise ValueError(f"uncertainty.links has {len(unc.links)} items for {n} links")
            sections += [
                (f"uncertainty.links[{i}].parameters", lu.parameters)
                for i, lu in enumerate(unc.links)
            ]
        for where, pu in sections:
            for name in ("inertia", "length") if not chain else ("link_inertia",):
                if getattr(pu, name) is not None:
                    raise ValueError(f"{where}.{name} does not exist for {what}")
        if unc.noise is not None and len(unc.noise.std) not in ({4, 4 * n} if chain else {4}):
            raise ValueError(
                f"uncertainty.noise.std has {len(unc.noise.std)} values; {what} takes "
                + (f"4 (every joint) or {4 * n} (4 per joint)" if chain else "4")
            )
        for name in ("max_torque", "max_rate"):
            v = getattr(unc.actuator, name, None) if unc.actuator else None
            if isinstance(v, list) and len(v) != (n if chain else -1):
                raise ValueError(
                    f"uncertainty.actuator.{name} has {len(v)} values for {n} joints"
                    if chain
                    else f"uncertainty.actuator.{name}: a list is for plant.kind chain"
                )
        return self

    @model_validator(mode="after")
    def _uncertainty_within_run(self) -> Experiment:
        T = self.simulation.duration
        unc = self.uncertainty
        sections = [("uncertainty", unc.parameters, unc.disturbances)]
        sections += [
            (f"uncertainty.links[{i}]", lu.parameters, lu.disturbances)
            for i, lu in enumerate(unc.links or [])
        ]
        for prefix, pu, dist in sections:
            for pname in ParameterUncertainty.model_fields:
                var = getattr(pu, pname)
                if var is None:
                    continue
                where = f"{prefix}.parameters.{pname}"
                for i, st in enumerate(var.steps):
                    if st.time > T:
                        raise ValueError(
                            f"{where}.steps[{i}].time ({st.time}) is after the run ({T} s)"
                        )
                for i, r in enumerate(var.ramps):
                    if r.start > T:
                        raise ValueError(
                            f"{where}.ramps[{i}].start ({r.start}) is after the run ({T} s)"
                        )
                low = var.worst_low()
                shared = getattr(unc.parameters, pname) if pu is not unc.parameters else None
                if shared is not None:  # a link's terms add to those of every link
                    low += shared.worst_low() - 1.0
                if low <= 0.0:
                    raise ValueError(
                        f"{where}: the variations can make {pname} non-positive "
                        f"(1 + worst-case relative change = {low:.3g})"
                    )
            for ch in ("link", "motor"):
                d = getattr(dist, ch)
                for i, st in enumerate(d.steps if d else []):
                    if st.time > T:
                        raise ValueError(
                            f"{prefix}.disturbances.{ch}.steps[{i}].time ({st.time}) is after "
                            f"the run ({T} s)"
                        )
        return self

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        if v in {".", ".."}:
            raise ValueError("name must not be '.' or '..'")
        return v

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json")

    def digest(self) -> str:
        """Short hash of the resolved experiment (names output folders)."""
        blob = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()[:8]


# ------------------------------------------------------------------------- errors and loading
def _loc(loc: tuple[Any, ...]) -> str:
    parts: list[str] = []
    for p in loc:
        if isinstance(p, int):
            parts.append(f"[{p}]")
        elif (
            p
            in {"sine", "multisine", "chebyshev", "rbf", "single-link", "chain", *CONTROLLER_KINDS}
            and parts
        ):
            continue  # discriminator tags pydantic inserts into the path
        elif str(p).startswith(("list[", "float", "function-")):
            continue
        else:
            parts.append(("." if parts else "") + str(p))
    return "".join(parts) or "(top level)"


def _short_repr(value: Any, limit: int = 60) -> str:
    """repr of a scalar, cut to ``limit`` characters (input is never formatted unbounded)."""
    text = (
        repr(value) if isinstance(value, str | int | float | bool | None) else type(value).__name__
    )
    return text if len(text) <= limit else text[: limit - 3] + "..."


def format_validation_error(err: ValidationError, source: str) -> str:
    """The first line names the file, the first bad field and the reason on its own; further
    problems follow, one per line."""
    problems: list[str] = []
    for e in err.errors()[:20]:
        where = _loc(tuple(e["loc"]))
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = "unknown field"
        got = e.get("input")
        shown = (
            ""
            if e["type"] in {"missing", "extra_forbidden"} or isinstance(got, dict | list)
            else f" (got {_short_repr(got)})"
        )
        line = f"{msg}{shown}" if where == "(top level)" else f"{where}: {msg}{shown}"
        if line not in problems:
            problems.append(line)
    first = f"{source}: {problems[0]}" if problems else f"{source}: invalid experiment"
    return "\n".join([first, *(f"  also {p}" for p in problems[1:])])


def validate(data: Any, source: str = "<experiment>") -> Experiment:
    if not isinstance(data, dict):
        raise ExperimentError(
            f"{source}: the experiment must be a mapping, got {type(data).__name__}"
        )
    try:
        return Experiment.model_validate(data)
    except ValidationError as err:
        raise ExperimentError(format_validation_error(err, source)) from None


def read_text_file(path: str | Path, what: str = "experiment") -> str:
    """The text of a small input file, or an ExperimentError that says what is wrong with it.
    OS failures other than a missing file (permission, I/O) propagate as OSError (exit 4)."""
    p = resolve_input(path)
    if p.is_dir():
        raise ExperimentError(f"{p}: is a folder, not {what} file")
    if not p.exists():
        hint = f"; shipped ones: {', '.join(shipped()[:6])}, ..." if shipped() else ""
        raise ExperimentError(f"{p}: no such {what} file{hint}")
    import stat

    if not stat.S_ISREG(p.stat().st_mode):  # a FIFO would hang, /dev/zero never ends
        raise ExperimentError(f"{p}: not a regular file; expected a YAML {what} file")
    with open(p, "rb") as fh:  # the size a file reports is not trusted: read at most limit + 1
        raw = fh.read(MAX_FILE_BYTES + 1)
    if len(raw) > MAX_FILE_BYTES:
        raise ExperimentError(
            f"{p}: more than {MAX_FILE_BYTES} bytes; {what} files are at most that"
        )
    try:
        if b"\0" in raw:
            raise UnicodeDecodeError("utf-8", raw, raw.index(b"\0"), raw.index(b"\0") + 1, "NUL")
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ExperimentError(f"{p}: not a text file (binary?); expected YAML") from None


SHIPPED = Path(__file__).resolve().parent / "configs"


def shipped() -> list[str]:
    """The experiments and overlays installed with fjm, as ``fjm run`` takes them."""
    if not SHIPPED.is_dir():
        return []
    return sorted(str(f.relative_to(SHIPPED).with_suffix("")) for f in SHIPPED.glob("*/*.yaml"))


def resolve_input(path: str | Path) -> Path:
    """``path`` if it exists, else a shipped file of that name (``paper/cnn`` is
    configs/paper/cnn.yaml of the installed package), else ``path``."""
    p = Path(path)
    if p.exists() or p.is_absolute():
        return p
    in_configs = p.parts[:1] == ("configs",) and len(p.parts) > 1
    for name in [p, Path(*p.parts[1:])] if in_configs else [p]:
        for cand in (SHIPPED / name, SHIPPED / name.with_name(name.name + ".yaml")):
            if cand.is_file():
                return cand
    return p


def parse_yaml_file(path: str | Path, what: str = "experiment") -> Any:
    """Parse a YAML input file; malformed or oversized YAML is an ExperimentError."""
    p = Path(path)
    text = read_text_file(p, what)
    try:
        return load_yaml(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        reason = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise ExperimentError(f"{p}: malformed YAML{where}: {str(reason)[:200]}") from None
    except RecursionError:  # belt and braces: _check_size limits the depth first
        raise ExperimentError(f"{p}: YAML nested too deeply") from None


def read_raw(path: str | Path, what: str = "experiment") -> dict[str, Any]:
    """Parse an experiment (or overlay) file to a plain dict (no validation)."""
    p = Path(path)
    data = parse_yaml_file(p, what)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ExperimentError(f"{p}: the {what} must be a mapping, got {type(data).__name__}")
    c = data.get("controller")
    if isinstance(c, dict) and c.get("kind") == "plugin" and isinstance(c.get("module"), str):
        module = Path(c["module"]).expanduser()
        if not module.is_absolute():  # a plugin's path is relative to the file that names it
            module = resolve_input(p).resolve().parent / module
            data = {**data, "controller": {**c, "module": os.path.normpath(module)}}
    return data


def deep_merge(base: dict[str, Any], overlay: dict[str, Any]) -> dict[str, Any]:
    """``overlay`` on top of ``base``: mappings merge key by key, anything else replaces."""
    out = dict(base)
    for k, v in overlay.items():
        out[k] = (
            deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
        )
    return out


def read_with_overlays(path: str | Path, overlays: list[str | Path] | None = None) -> dict:
    """The experiment file with each ``--overlay`` file merged on top, in order."""
    data = read_raw(path)
    for ov in overlays or []:
        layer = read_raw(ov, "overlay")
        data = _drop_switched_kinds(deep_merge(data, layer), layer)
    return data


def _drop_switched_kinds(merged: dict[str, Any], layer: dict[str, Any]) -> dict[str, Any]:
    """Where a layer sets the ``kind`` of a union section, keep only the fields of the new kind
    (as ``--set`` does): the old kind's fields would otherwise be unknown fields."""
    for dotted, variants in _UNIONS.items():
        keys = dotted.split(".")
        node_l: Any = layer
        node_m: Any = merged
        for k in keys:
            node_l = node_l.get(k) if isinstance(node_l, dict) else None
            node_m = node_m.get(k) if isinstance(node_m, dict) else None
        kind = node_l.get("kind") if isinstance(node_l, dict) else None
        if isinstance(node_m, dict) and isinstance(kind, str):
            model = variants.get(kind)
            if model is not None:
                for k in [k for k in node_m if k not in model.model_fields]:
                    del node_m[k]
    return merged


def load_experiment(
    path: str | Path,
    overrides: list[str] | None = None,
    overlays: list[str | Path] | None = None,
) -> Experiment:
    """Read, merge ``--overlay`` files, apply ``--set`` overrides, validate."""
    data = read_with_overlays(path, overlays)
    data = apply_overrides(data, overrides or [], source=str(path))
    source = " + ".join([str(path), *map(str, overlays or [])])
    exp = validate(data, source)
    if overlays or overrides:
        original = read_raw(path)
        if exp.reported:
            exp = only_if_reported(exp, original)
        exp = named_for_what_it_is(exp, original, overrides or [])
    return exp


def named_for_what_it_is(
    exp: Experiment, original: dict[str, Any], overrides: list[str]
) -> Experiment:
    """A run whose controller --set or an overlay switched is named after it: the file's name
    plus the new controller (paper-cnn with the RBF network is paper-cnn+rbf), unless the name
    itself was set."""
    from fjm_cli.result import controller_label

    if any(o.split("=", 1)[0].strip() == "name" for o in overrides):
        return exp
    try:
        before = controller_label(validate(original).to_dict())
    except ExperimentError:
        return exp
    after = controller_label(exp.to_dict())
    if before == after:
        return exp
    return exp.model_copy(update={"name": f"{exp.name}+{after}"[:80]})


def only_if_reported(exp: Experiment, original: dict[str, Any]) -> Experiment:
    """``exp`` without its ``reported`` values unless it is still the experiment they were
    published for (the file as written, up to name and description)."""

    def core(d: dict[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in d.items() if k not in {"name", "description", "reported"}}

    try:
        same = core(validate(original).to_dict()) == core(exp.to_dict())
    except ExperimentError:
        same = False
    return exp if same else exp.model_copy(update={"reported": {}})


# ------------------------------------------------------------------------------- --set paths
_UNIONS: dict[str, dict[str, type[BaseModel]]] = {
    "plant": {"single-link": PlantConfig, "chain": ChainPlantConfig},
    "reference": {"sine": SineReference, "multisine": MultisineReference},
    "controller": CONTROLLER_KINDS,
    "controller.approximator": {"chebyshev": ChebyshevConfig, "rbf": RBFConfig},
}

Schema = type[BaseModel] | tuple[str, Any] | None  # a section, ("list", item annotation), a leaf


def _candidates(ann: Any) -> list[Any]:
    """The models and list annotations a field annotation allows, in order."""
    origin = typing.get_origin(ann)
    if origin is typing.Annotated:
        return _candidates(typing.get_args(ann)[0])
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return [ann]
    if origin in (list, dict):
        return [ann]
    if origin in (typing.Union, types.UnionType):
        return [c for a in typing.get_args(ann) for c in _candidates(a)]
    return []


def _kind_of(model: type[BaseModel]) -> Any:
    f = model.model_fields.get("kind")
    args = typing.get_args(f.annotation) if f is not None else ()
    return args[0] if args else None


def _resolve(ann: Any, node: Any) -> Schema:
    """What a field annotated ``ann`` holds, given its current data ``node``: the model of
    the node's kind (the first, default one without a kind), or a list."""
    cands = _candidates(ann)
    lists = [c for c in cands if typing.get_origin(c) is list]
    dicts = [c for c in cands if typing.get_origin(c) is dict]
    models = [c for c in cands if c not in lists and c not in dicts]
    if lists and (isinstance(node, list) or not models):
        return ("list", typing.get_args(lists[0])[0])
    if dicts and not models:  # a mapping of free keys (a plugin's params): any name
        return ("dict", typing.get_args(dicts[0])[1])
    if not models:
        return None
    kind = node.get("kind") if isinstance(node, dict) else None
    return next((m for m in models if _kind_of(m) == kind), models[0])


def _is_index(key: str) -> bool:
    """A list index as typed: ASCII digits only (``'²'.isdigit()`` is True)."""
    return key.isascii() and key.isdigit()


def _schema_at(path: list[str], data: Any) -> tuple[Schema, Any]:
    """The schema at ``path`` and the data there (None where absent)."""
    schema: Schema = Experiment
    node: Any = data
    for key in path:
        if isinstance(schema, tuple) and schema[0] == "dict":
            node = node.get(key) if isinstance(node, dict) else None
            schema = _resolve(schema[1], node)
            continue
        if isinstance(schema, tuple):
            if not (isinstance(node, list) and _is_index(key) and int(key) < len(node)):
                return None, None
            node = node[int(key)]
            schema = _resolve(schema[1], node)
            continue
        field = schema.model_fields.get(key) if schema is not None else None
        if field is None:
            return None, None
        node = node.get(key) if isinstance(node, dict) else None
        schema = _resolve(field.annotation, node)
    return schema, node


def is_int_field(path: list[str] | tuple[str, ...], data: dict[str, Any]) -> bool:
    """Whether the leaf at ``path`` is a whole number (order, nodes, record_every, seeds)."""
    parent, _ = _schema_at(list(path[:-1]), data)
    if isinstance(parent, tuple) and parent[0] == "dict":
        return False  # a plugin checks its own whole-number parameters
    if isinstance(parent, tuple):
        ann = parent[1]
    elif isinstance(parent, type) and path and path[-1] in parent.model_fields:
        ann = parent.model_fields[path[-1]].annotation
    else:
        return False
    while typing.get_origin(ann) is typing.Annotated:
        ann = typing.get_args(ann)[0]
    if typing.get_origin(ann) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(ann) if a is not type(None)]
        ann = args[0] if len(args) == 1 else None
        while typing.get_origin(ann) is typing.Annotated:
            ann = typing.get_args(ann)[0]
    return ann is int


def _model_at(path: list[str], data: dict[str, Any]) -> type[BaseModel] | None:
    """The pydantic model that describes the mapping at ``path`` (for the current kinds)."""
    schema, _ = _schema_at(path, data)
    return schema if isinstance(schema, type) else None


def valid_keys(prefix: list[str], data: dict[str, Any]) -> list[str]:
    """The fields of the section at ``prefix``, or the indices of the list there."""
    schema, node = _schema_at(prefix, data)
    if isinstance(schema, tuple) and schema[0] == "dict":
        return [str(k) for k in node] if isinstance(node, dict) else []
    if isinstance(schema, tuple):
        return [str(i) for i in range(len(node))] if isinstance(node, list) else []
    return list(schema.model_fields) if schema is not None else []


def _all_paths(data: dict[str, Any]) -> list[str]:
    out: list[str] = []

    def walk(prefix: list[str]) -> None:
        for k in valid_keys(prefix, data):
            p = [*prefix, k]
            out.append(".".join(p))
            if _schema_at(p, data)[0] is not None:
                walk(p)

    walk([])
    return out


def parse_override(text: str) -> tuple[list[str], Any]:
    if "=" not in text:
        raise ExperimentError(f"--set {text!r}: expected PATH=VALUE, e.g. controller.gains.k1=2.0")
    path, _, raw = text.partition("=")
    keys = [k for k in path.strip().split(".")]
    if not path.strip() or any(not k for k in keys):
        raise ExperimentError(f"--set {text!r}: empty path component")
    try:
        value = load_yaml(raw) if raw.strip() else None
    except yaml.YAMLError as err:
        raise ExperimentError(f"--set {text!r}: value is not valid YAML ({err})") from None
    return keys, value


def set_path(data: dict[str, Any], keys: list[str], value: Any, source: str, text: str) -> None:
    """Set ``data[keys...] = value`` after checking the path against the schema."""
    for i, key in enumerate(keys):
        schema, node = _schema_at(keys[:i], data)
        if isinstance(schema, tuple) and schema[0] == "dict":  # free keys; the model checks
            continue
        if isinstance(schema, tuple):  # a list: the key must index an item
            where, prefix = ".".join(keys[: i + 1]), ".".join(keys[:i])
            items = len(node) if isinstance(node, list) else 0
            if not _is_index(key) or int(key) >= items:
                what = "is not a list index" if not _is_index(key) else "is out of range"
                has = f"it has items 0..{items - 1}" if items else "it has no items here"
                raise ExperimentError(
                    f"{source}: --set {text!r}: {where}: {key!r} {what} ({prefix} is a list; "
                    f"{has}; set the whole list with --set {prefix}=[...])"
                )
            continue
        allowed = valid_keys(keys[:i], data)
        if key not in allowed:
            where = ".".join(keys[: i + 1])
            near = difflib.get_close_matches(where, _all_paths(data), n=3, cutoff=0.5)
            if not near:
                near = [".".join([*keys[:i], k]) for k in allowed][:6]
            hint = f"; did you mean {', '.join(near)}?" if near else ""
            raise ExperimentError(f"{source}: --set {text!r}: unknown field {where}{hint}")
    node: Any = data
    for key in keys[:-1]:
        if isinstance(node, list):
            if not isinstance(node[int(key)], dict | list):
                node[int(key)] = {}  # an item that is not a section yet becomes one
            node = node[int(key)]
            continue
        nxt = node.get(key)
        if not isinstance(nxt, dict | list):
            nxt = {}
            node[key] = nxt
        node = nxt
    if isinstance(node, list):
        node[int(keys[-1])] = value
        return
    node[keys[-1]] = value
    dotted_parent = ".".join(keys[:-1])
    if keys[-1] == "kind" and dotted_parent in _UNIONS and isinstance(value, str):
        # Switching the kind keeps only the fields the new kind has (rbf has no `order`).
        model = _UNIONS[dotted_parent].get(value)
        if model is not None:
            for k in list(node):
                if k not in model.model_fields:
                    del node[k]


def apply_overrides(data: dict[str, Any], overrides: list[str], source: str) -> dict[str, Any]:
    out = json.loads(json.dumps(data, default=str)) if overrides else data
    for text in overrides:
        keys, value = parse_override(text)
        set_path(out, keys, value, source, text)
    return out
