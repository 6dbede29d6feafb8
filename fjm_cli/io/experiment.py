"""The experiment file as one pydantic model, its cross-section checks, and validation errors
as one line that names the file, the field and the reason.
"""

from __future__ import annotations

import hashlib
import json
from typing import Annotated, Any

from pydantic import (
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from fjm_cli.io import kinds
from fjm_cli.io.controller_models import (
    NeuralController,
    _default_kind,
)
from fjm_cli.io.models import (
    ChainPlantConfig,
    Finite,
    Plant,
    PlantConfig,
    Reference,
    SimulationConfig,
    SineReference,
    TrajectoryReference,
    _Model,
)
from fjm_cli.io.uncertainty_models import (
    MetricName,
    ParameterUncertainty,
    Uncertainty,
)
from fjm_cli.io.yamlio import (
    ExperimentError,
)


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
    controller: kinds.Controller = Field(default_factory=NeuralController)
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

    def references(self) -> list[Any]:
        """One reference per joint. One ``trajectory`` mapping for a chain reads one column
        per joint: joint i takes column ``column + i``."""
        r = self.reference
        if isinstance(r, list):
            return list(r)
        if isinstance(r, TrajectoryReference) and self.is_chain:
            return [r.model_copy(update={"column": r.column + i}) for i in range(self.n_joints)]
        return [r] * self.n_joints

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
        for i, r in enumerate(self.references()):
            if isinstance(r, TrajectoryReference):
                from fjm_cli.io.trajectory import read_samples

                try:
                    t, _, _ = read_samples(r.file, r.column)
                except ValueError as err:
                    if not chain:
                        raise
                    raise ValueError(f"reference of joint {i} (column {r.column}): {err}") from None
                d = self.simulation.duration
                if t[0] > 0.0 or t[-1] < d:
                    raise ValueError(
                        f"reference.file {r.file}: its samples span {float(t[0])!r}-"
                        f"{float(t[-1])!r} s; they must cover the run, 0-{d!r} s "
                        "(simulation.duration)"
                    )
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


def _loc(loc: tuple[Any, ...]) -> str:
    parts: list[str] = []
    for p in loc:
        if isinstance(p, int):
            parts.append(f"[{p}]")
        elif (
            p
            in {
                "sine",
                "multisine",
                "point-to-point",
                "trajectory",
                "chebyshev",
                "rbf",
                "single-link",
                "chain",
                *kinds.KINDS,
            }
            and parts
        ):
            continue  # discriminator tags pydantic inserts into the path
        elif str(p).startswith(("list[", "float", "function-", "tagged-union[")):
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
        if e["type"] == "list_type" and isinstance(got, dict) and problems:
            continue  # the list arm of a mapping-or-list field, after the mapping's own problem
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
