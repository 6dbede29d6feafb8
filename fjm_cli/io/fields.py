"""The experiment-field reference of docs/experiment-files.md, generated from the pydantic models.

`python -m fjm_cli.io.fields` prints it; a test keeps that copy equal to it.
"""

from __future__ import annotations

import types
import typing
from typing import Any

from pydantic import BaseModel
from pydantic_core import PydanticUndefined

from fjm_cli.io import config as c

SECTIONS: list[tuple[str, type[BaseModel]]] = [
    ("", c.Experiment),
    ("plant", c.PlantConfig),
    ("plant (kind: chain)", c.ChainPlantConfig),
    ("plant.links[]", c.LinkConfig),
    ("reference (kind: sine)", c.SineReference),
    ("reference (kind: multisine)", c.MultisineReference),
    ("reference.terms[]", c.SineTerm),
    ("reference (kind: point-to-point)", c.PointToPointReference),
    ("reference (kind: trajectory)", c.TrajectoryReference),
    ("controller (kind: neural)", c.NeuralController),
    ("controller.gains", c.GainsConfig),
    ("controller.approximator (kind: chebyshev)", c.ChebyshevConfig),
    ("controller.approximator (kind: rbf)", c.RBFConfig),
    ("controller.adaptation (kind: neural)", c.AdaptationConfig),
    ("controller (kind: exact)", c.ExactController),
    ("controller (kind: pd)", c.PDController),
    ("controller (kind: model-neural)", c.ModelNeuralController),
    ("controller.adaptation (kind: model-neural)", c.ModelNeuralAdaptation),
    ("controller.adaptive_inertia (kind: model-neural)", c.AdaptiveInertia),
    ("controller.observer (kind: model-neural)", c.Observer),
    ("controller (kind: none)", c.NoController),
    ("simulation", c.SimulationConfig),
    ("uncertainty.parameters.<parameter>", c.ParameterVariation),
    ("uncertainty.parameters.<parameter>.drift", c.Drift),
    ("uncertainty.parameters.<parameter>.steps[]", c.ParamStep),
    ("uncertainty.parameters.<parameter>.ramps[]", c.Ramp),
    ("uncertainty.disturbances.<link|motor>", c.Disturbance),
    ("uncertainty.disturbances.<link|motor>.sines[]", c.SineTorque),
    ("uncertainty.disturbances.<link|motor>.steps[]", c.StepTorque),
    ("uncertainty.disturbances.<link|motor>.random", c.RandomTorque),
    ("uncertainty", c.Uncertainty),
    ("uncertainty.noise", c.Noise),
    ("uncertainty.actuator", c.Actuator),
    ("uncertainty.friction.<link|motor>", c.FrictionTerm),
]


def _default(field: Any) -> str:
    if field.default_factory is not None:
        try:
            v = field.default_factory()
        except TypeError:
            return "(required)"
        return "(section)" if isinstance(v, BaseModel) else f"`{v}`"
    if field.default is PydanticUndefined:
        return "(required)"
    return f"`{field.default}`" if field.default not in ("", None) else f"`{field.default!r}`"


def _is_section(ann: Any) -> bool:
    args = typing.get_args(ann) or (ann,)
    for a in args:
        if isinstance(a, types.UnionType | typing._UnionGenericAlias):  # type: ignore[attr-defined]
            return _is_section(a)
        if isinstance(a, type) and issubclass(a, BaseModel):
            return True
    return False


def reference_markdown() -> str:
    lines: list[str] = []
    for prefix, model in SECTIONS:
        for name, field in model.model_fields.items():
            if _is_section(field.annotation) and name not in {
                "terms",
                "steps",
                "ramps",
                "sines",
                "links",
                "reference",
            }:
                continue
            if name in {"steps", "ramps", "sines"}:
                continue  # listed as their own sections
            path = f"{prefix.split(' ')[0]}.{name}" if prefix else name
            where = f" ({prefix.split('(')[1]}" if "(" in prefix else ""
            desc = (field.description or model.__doc__ or "").strip().splitlines()[0]
            cells = [f"`{path}`{where}", _default(field), desc]
            lines.append("| " + " | ".join(x.replace("|", "\\|") for x in cells) + " |")
    head = "| field | default | meaning [units] |\n|---|---|---|"
    return head + "\n" + "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(reference_markdown(), end="")
