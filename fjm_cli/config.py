"""Experiment files: pydantic models of the DESIGN.md contract, loading and ``--set`` overrides.

This is the validation edge. Everything here is converted to plain tuples and arrays (see
``fjm_cli.simulate.build``) before the numerical core sees it.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import re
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


class ExperimentError(ValueError):
    """Invalid experiment input; the message names the file, the field path and the reason."""


# ---------------------------------------------------------------------------------------- YAML
class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads 1e-4 (no dot) as a float, as users write it."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+][0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


def load_yaml(text: str) -> Any:
    return yaml.load(text, Loader=_Loader)  # a SafeLoader subclass: no arbitrary objects


def dump_yaml(data: Any) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None)


# -------------------------------------------------------------------------------------- models
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class PlantConfig(_Model):
    """Single-link flexible joint, eq. (1). Defaults are Liu's chap6_5 values (notes.md)."""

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
    """Gaussian RBF network h_j = exp(-||x - c_j||^2 / (2 b^2)), input the state x."""

    kind: Literal["rbf"] = Field(description="rbf")
    nodes: Annotated[int, Field(ge=1, le=1000)] = Field(5, description="number of nodes")
    centers: Finite | list[Annotated[list[Finite], Field(min_length=4, max_length=4)]] = Field(
        0.0, description="one value for every coordinate of every centre, or a nodes x 4 list"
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


class ControllerConfig(_Model):
    gains: GainsConfig = Field(default_factory=GainsConfig)
    approximator: Approximator = Field(default_factory=ChebyshevConfig)
    adaptation: AdaptationConfig = Field(default_factory=AdaptationConfig)


class SimulationConfig(_Model):
    dt: Positive = Field(1.0e-4, description="fixed RK4 step [s]")
    duration: Positive = Field(30.0, description="horizon [s]")
    steady_state_from: NonNegative = Field(15.0, description="start of max_ss_error window [s]")
    record_every: Annotated[int, Field(ge=1)] = Field(10, description="keep every N-th step")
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
    """Which plant parameters vary in time (relative to the plant section's values)."""

    link_inertia: ParameterVariation | None = None
    motor_inertia: ParameterVariation | None = None
    mass: ParameterVariation | None = None
    com_distance: ParameterVariation | None = None
    stiffness: ParameterVariation | None = None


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
    seed: Annotated[int, Field(ge=0)] = Field(0, description="seed of the random sequence")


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

    std: Annotated[list[NonNegative], Field(min_length=4, max_length=4)] = Field(
        description="per state [rad, rad/s, rad, rad/s]"
    )
    seed: Annotated[int, Field(ge=0)] = Field(0, description="seed of the noise")


class Actuator(_Model):
    max_torque: Positive | None = Field(None, description="saturation |tau| <= this [N m]")
    max_rate: Positive | None = Field(None, description="rate limit |dtau/dt| <= this [N m/s]")


class Uncertainty(_Model):
    """What the controller does not know: it acts on the plant alone. Absent means nominal."""

    parameters: ParameterUncertainty = Field(default_factory=ParameterUncertainty)
    disturbances: Disturbances = Field(default_factory=Disturbances)
    noise: Noise | None = None
    actuator: Actuator | None = None


MetricName = Literal[
    "itae", "iae", "ise", "rmse", "max_abs_error", "max_ss_error", "control_energy", "max_abs_tau"
]


class Experiment(_Model):
    """One experiment: plant, reference, controller and simulation settings."""

    name: Annotated[str, Field(min_length=1, max_length=80, pattern=r"^[A-Za-z0-9_.+-]+$")] = Field(
        "experiment", description="names output folders; letters, digits, _ . + -"
    )
    description: str = Field("", description="free text")
    plant: PlantConfig = Field(default_factory=PlantConfig)
    reference: Reference = Field(default_factory=SineReference)
    controller: ControllerConfig = Field(default_factory=ControllerConfig)
    simulation: SimulationConfig = Field(default_factory=SimulationConfig)
    uncertainty: Uncertainty = Field(default_factory=Uncertainty)
    reported: dict[MetricName, Finite] = Field(
        default_factory=dict,
        description="published values of metrics for this experiment, shown beside ours",
    )

    @model_validator(mode="after")
    def _uncertainty_within_run(self) -> Experiment:
        T = self.simulation.duration
        pu = self.uncertainty.parameters
        for pname in ParameterUncertainty.model_fields:
            var = getattr(pu, pname)
            if var is None:
                continue
            where = f"uncertainty.parameters.{pname}"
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
            if var.worst_low() <= 0.0:
                raise ValueError(
                    f"{where}: the variations can make {pname} non-positive "
                    f"(1 + worst-case relative change = {var.worst_low():.3g})"
                )
        for ch in ("link", "motor"):
            d = getattr(self.uncertainty.disturbances, ch)
            for i, st in enumerate(d.steps if d else []):
                if st.time > T:
                    raise ValueError(
                        f"uncertainty.disturbances.{ch}.steps[{i}].time ({st.time}) is after "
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
        elif p in {"sine", "multisine", "chebyshev", "rbf"} and parts:
            continue  # discriminator tags pydantic inserts into the path
        elif str(p).startswith(("list[", "float", "function-")):
            continue
        else:
            parts.append(("." if parts else "") + str(p))
    return "".join(parts) or "(top level)"


def format_validation_error(err: ValidationError, source: str) -> str:
    lines = [f"{source}: invalid experiment"]
    seen = set()
    for e in err.errors():
        where = _loc(tuple(e["loc"]))
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = "unknown field"
        key = (where, msg)
        if key in seen:
            continue
        seen.add(key)
        got = e.get("input")
        shown = (
            ""
            if e["type"] in {"missing", "extra_forbidden"} or isinstance(got, dict)
            else f" (got {got!r})"
        )
        lines.append(f"  {msg}{shown}" if where == "(top level)" else f"  {where}: {msg}{shown}")
    return "\n".join(lines)


def validate(data: Any, source: str = "<experiment>") -> Experiment:
    if not isinstance(data, dict):
        raise ExperimentError(
            f"{source}: the experiment must be a mapping, got {type(data).__name__}"
        )
    try:
        return Experiment.model_validate(data)
    except ValidationError as err:
        raise ExperimentError(format_validation_error(err, source)) from None


def read_raw(path: str | Path) -> dict[str, Any]:
    """Parse an experiment file to a plain dict (no validation)."""
    p = Path(path)
    if not p.is_file():
        raise ExperimentError(f"{p}: no such experiment file")
    try:
        data = load_yaml(p.read_text())
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        reason = getattr(err, "problem", None) or str(err)
        raise ExperimentError(f"{p}: malformed YAML{where}: {reason}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ExperimentError(f"{p}: the experiment must be a mapping, got {type(data).__name__}")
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
        data = deep_merge(data, read_raw(ov))
    return data


def load_experiment(
    path: str | Path,
    overrides: list[str] | None = None,
    overlays: list[str | Path] | None = None,
) -> Experiment:
    """Read, merge ``--overlay`` files, apply ``--set`` overrides, validate."""
    data = read_with_overlays(path, overlays)
    data = apply_overrides(data, overrides or [], source=str(path))
    source = " + ".join([str(path), *map(str, overlays or [])])
    return validate(data, source)


# ------------------------------------------------------------------------------- --set paths
_UNIONS: dict[str, dict[str, type[BaseModel]]] = {
    "reference": {"sine": SineReference, "multisine": MultisineReference},
    "controller.approximator": {"chebyshev": ChebyshevConfig, "rbf": RBFConfig},
}


def _model_at(path: list[str], data: dict[str, Any]) -> type[BaseModel] | None:
    """The pydantic model that describes the mapping at ``path`` (for the current kinds)."""
    model: type[BaseModel] = Experiment
    for i, key in enumerate(path):
        dotted = ".".join(path[: i + 1])
        if dotted in _UNIONS:
            node: Any = data
            for k in path[: i + 1]:
                node = node.get(k, {}) if isinstance(node, dict) else {}
            variants = _UNIONS[dotted]
            kind = node.get("kind") if isinstance(node, dict) else None
            model = variants.get(kind, next(iter(variants.values())))
            continue
        field = model.model_fields.get(key)
        sub = _submodel(getattr(field, "annotation", None))
        if sub is None:
            return None
        model = sub
    return model


def _submodel(ann: Any) -> type[BaseModel] | None:
    """The model of a field annotated ``Model`` or ``Model | None``."""
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    models = [a for a in typing.get_args(ann) if isinstance(a, type) and issubclass(a, BaseModel)]
    return models[0] if len(models) == 1 and type(None) in typing.get_args(ann) else None


def valid_keys(prefix: list[str], data: dict[str, Any]) -> list[str]:
    model = _model_at(prefix, data)
    if model is None:
        return []
    return list(model.model_fields)


def _all_paths(data: dict[str, Any]) -> list[str]:
    out: list[str] = []

    def walk(prefix: list[str]) -> None:
        for k in valid_keys(prefix, data):
            p = [*prefix, k]
            out.append(".".join(p))
            if _model_at(p, data) is not None:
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
        allowed = valid_keys(keys[:i], data)
        if key not in allowed:
            where = ".".join(keys[: i + 1])
            near = difflib.get_close_matches(where, _all_paths(data), n=3, cutoff=0.5)
            if not near:
                near = [".".join([*keys[:i], k]) for k in allowed][:6]
            hint = f"; did you mean {', '.join(near)}?" if near else ""
            raise ExperimentError(f"{source}: --set {text!r}: unknown field {where}{hint}")
    node = data
    for key in keys[:-1]:
        nxt = node.get(key)
        if not isinstance(nxt, dict):
            nxt = {}
            node[key] = nxt
        node = nxt
    node[keys[-1]] = value
    dotted_parent = ".".join(keys[:-1])
    if keys[-1] == "kind" and dotted_parent in _UNIONS:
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
