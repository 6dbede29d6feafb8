"""fjm: adaptive neural-network backstepping control of flexible-joint manipulators.

The numerical core (plant, reference, approximators, controllers, integrator, metrics, closed
loop) knows nothing of YAML, typer, HDF5 or matplotlib. ``fjm_cli.simulate(experiment)`` is
the Python API (``fjm_cli.simulation`` holds it).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

__all__ = ["__version__", "compare", "simulate", "sweep"]

if TYPE_CHECKING:
    from fjm_cli.api import compare, sweep
    from fjm_cli.simulation import simulate


def __dir__() -> list[str]:
    return sorted(__all__)


def __getattr__(name: str) -> Any:  # lazy: `import fjm_cli` loads neither numba nor pydantic
    if name == "simulate":
        from fjm_cli.simulation import simulate

        return simulate
    if name in {"compare", "sweep"}:
        from fjm_cli import api

        return getattr(api, name)
    raise AttributeError(name)
