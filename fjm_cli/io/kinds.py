"""One registry of controller kinds: each kind registered once, with what fjm needs of it.

Nothing else in fjm matches controller kinds by name: the experiment file's controller union,
the ``--set`` schema, the builders of the loop, the labels of tables, the robust study's grids,
the chain and batched-loop checks and the compile warm-up read this table, and an unknown kind
is an error, never tau = 0. A new built-in kind is a pydantic model in
``fjm_cli.io.controller_models``, its parts in a module of ``fjm_cli.controllers`` and one
entry here; a user's controller needs none of that (``fjm_cli.controllers.plugin``).

Builders are named as ``module:function`` and imported when first called: the registry belongs
to the experiment file's layer, and the builders to the layer above it (``fjm_cli.sim``),
which imports this one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from importlib import import_module
from pathlib import Path
from typing import Annotated, Any, Union

from pydantic import Field

from fjm_cli.io import controller_models as config


@dataclass(frozen=True)
class Kind:
    name: str
    model: type  # its section of the experiment file
    build: Callable[[Any, Any], tuple]  # (section, PlantParams) -> (controller part, z0)
    build_chain: Callable[[Any, Any, Any], tuple] | None  # (section, exp, ChainParams); None:
    # single-link only
    label: Callable[[dict[str, Any]], str]  # the short name of tables and figures
    grid_second: str | None = None  # the robust study's second grid axis (after the gains)
    grid: bool = False  # the robust study sweeps its gains
    sized: bool = False  # it has a network whose size the robust study sweeps
    batched: bool = False  # fjm_cli.sim.batch may run it in the batched loop
    warm: dict[str, Any] | None = None  # a controller section that compiles it (None: none)
    residuals: bool = False  # it records f1/f2_true and _hat (the robust study's learning)
    doc: str = ""


def _net(c: dict[str, Any]) -> str:
    return str((c.get("approximator") or {}).get("kind", "chebyshev"))


def _simulation(name: str) -> Callable:
    """The builder ``name`` of ``fjm_cli.sim.simulation``, imported when first called."""
    where = "fjm_cli.sim.simulation"

    def call(*args: Any) -> tuple:
        return getattr(import_module(where), name)(*args)

    call.__name__ = name
    call.__qualname__ = f"{where}:{name}"
    return call


KINDS: dict[str, Kind] = {
    k.name: k
    for k in (
        Kind(
            "neural", config.NeuralController, _simulation("neural_part_of"),
            _simulation("neural_chain_part"), _net,
            grid_second="controller.adaptation.leakage", grid=True, sized=True, batched=True,
            warm={}, doc="the paper's adaptive backstepping, CNN or RBF",
        ),
        Kind(
            "model-neural", config.ModelNeuralController, _simulation("model_neural_part"),
            _simulation("model_neural_chain_part"), lambda c: f"model-{_net(c)}",
            grid_second="controller.adaptation.sigma", grid=True, sized=True, batched=True,
            warm={}, residuals=True,
            doc="nominal-model backstepping with neural residuals",
        ),
        Kind(
            "exact", config.ExactController, _simulation("exact_part"), None,
            lambda c: "exact", grid=True, batched=True, warm={},
            doc="backstepping with the true model",
        ),
        Kind(
            "pd", config.PDController, _simulation("pd_part"), _simulation("pd_chain_part"),
            lambda c: "pd", batched=True, warm={"kp": 1.0, "kd": 0.1},
            doc="flatness feed-forward + motor PD",
        ),
        Kind(
            "none", config.NoController, _simulation("none_part"),
            _simulation("none_chain_part"), lambda c: "none", batched=True, warm={},
            doc="tau = 0",
        ),
        Kind(
            "plugin", config.PluginController, _simulation("plugin_part"), None,
            lambda c: Path(str(c.get("module", "plugin"))).stem,
            doc="a user's controller from one Python file",
        ),
    )
}  # fmt: skip


MODELS: dict[str, type] = {name: k.model for name, k in KINDS.items()}
# The experiment file's controller section: the union of the kinds' models, told apart by kind.
Controller = Annotated[Union[tuple(MODELS.values())], Field(discriminator="kind")]  # noqa: UP007


def get(name: str) -> Kind:
    """The kind ``name``, or a ValueError that lists the known ones."""
    kind = KINDS.get(name)
    if kind is None:
        raise ValueError(f"controller.kind {name!r}: unknown; choose from {', '.join(KINDS)}")
    return kind


def label(experiment: dict[str, Any]) -> str:
    """The short name of an experiment's controller (a table's network column)."""
    c = experiment.get("controller", {}) or {}
    kind = KINDS.get(str(c.get("kind", "neural")))
    return kind.label(c) if kind is not None else str(c.get("kind"))
