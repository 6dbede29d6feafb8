"""The pydantic models of the uncertainty section: what acts on the plant that the controller
does not know (``fjm_cli.sim.uncertainty`` turns them into the loop's arrays).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import (
    Field,
    model_validator,
)

from fjm_cli.core.metric_names import METRIC_KEYS
from fjm_cli.io.models import (
    MAX_LINKS,
    Finite,
    NonNegative,
    Positive,
    _Model,
)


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


class FrictionTerm(_Model):
    """Friction on one equation of (1): the torque -(viscous v + coulomb tanh(v / velocity)),
    v the link's or the motor's speed; the tanh keeps the right-hand side smooth."""

    viscous: NonNegative = Field(0.0, description="viscous coefficient [N m s/rad]")
    coulomb: NonNegative = Field(0.0, description="Coulomb level [N m]")
    velocity: Positive = Field(0.01, description="v_s of tanh(v / v_s) [rad/s]")


class Friction(_Model):
    """Friction on the link and on the motor (of every joint of a chain; ``uncertainty.links``
    adds a joint's own). No controller's nominal model knows it."""

    link: FrictionTerm | None = None
    motor: FrictionTerm | None = None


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
    friction: Friction | None = None


class Uncertainty(_Model):
    """What the controller does not know: it acts on the plant alone. Absent means nominal."""

    parameters: ParameterUncertainty = Field(default_factory=ParameterUncertainty)
    disturbances: Disturbances = Field(default_factory=Disturbances)
    noise: Noise | None = None
    actuator: Actuator | None = None
    friction: Friction | None = None
    links: Annotated[list[LinkUncertainty], Field(max_length=MAX_LINKS)] | None = Field(
        None, description="chain only: one item per link, its own parameter terms and torques"
    )


MetricName = Literal[METRIC_KEYS]  # type: ignore[valid-type]
