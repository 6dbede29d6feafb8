"""The pydantic models of the plant, the reference and the simulation sections
(docs/experiment-files.md)."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    model_validator,
)

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]


NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]


Finite = Annotated[float, Field(allow_inf_nan=False)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class PlantConfig(_Model):
    """Single-link flexible joint, eq. (1). Defaults are Liu's chap6_5 values (docs/paper.md)."""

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
    """Planar n-link flexible-joint chain in a vertical plane (docs/chain.md)."""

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


class PointToPointReference(_Model):
    """Moves from start to target in move_time along the degree-9 polynomial whose derivatives
    1-4 vanish at both ends, each followed by a dwell; with repeat N, N moves back and forth."""

    kind: Literal["point-to-point"] = Field(description="point-to-point")
    start: Finite = Field(0.0, description="q0, the angle before the first move [rad]")
    target: Finite = Field(description="q1, the angle of the first move's end [rad]")
    move_time: Positive = Field(2.0, description="T, the duration of one move [s]")
    dwell: NonNegative = Field(3.0, description="the hold after each move [s]")
    start_time: NonNegative = Field(0.0, description="when the first move starts [s]")
    repeat: Annotated[int, Field(ge=1, le=10_000)] = Field(
        1, description="moves, alternately to target and back to start"
    )

    @model_validator(mode="after")
    def _moves(self) -> PointToPointReference:
        if self.target == self.start:
            raise ValueError("target equals start: there is no move")
        return self


class TrajectoryReference(_Model):
    """A recorded trajectory: a CSV file of time [s] and angle [rad] (a header line is
    allowed), fitted by a degree-5 smoothing spline, C^4 (its derivatives feed the laws)."""

    kind: Literal["trajectory"] = Field(description="trajectory")
    file: str = Field(description="the CSV file, relative to the experiment file")
    column: Annotated[int, Field(ge=1, le=1000)] = Field(
        1, description="the column of the angle (column 0 is time)"
    )
    smoothing: NonNegative = Field(
        0.0,
        description="the spline's s, the sum of squared residuals allowed; 0 interpolates [rad^2]",
    )
    sha256: str | None = Field(
        None,
        description="checksum of the file, filled in when it is read (an edit is a new experiment)",
    )

    @model_validator(mode="before")
    @classmethod
    def _read(cls, data: Any) -> Any:
        """Check the file (enough samples, time increasing, no NaN) and store its checksum."""
        if not isinstance(data, dict) or not isinstance(data.get("file"), str):
            return data
        from fjm_cli.io.trajectory import read_samples

        column = data.get("column", 1)
        if not isinstance(column, int) or isinstance(column, bool) or column < 1:
            return data  # the field's own check names it
        _, _, sha = read_samples(data["file"], column)
        return {**data, "sha256": sha}


Reference = Annotated[
    SineReference | MultisineReference | PointToPointReference | TrajectoryReference,
    Field(discriminator="kind"),
]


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
    error_bound: Positive | None = Field(
        math.pi,
        description="a tracking error |e1| beyond this counts as diverged (reason: error "
        "bound); null: no bound [rad]",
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
