"""fjm: adaptive neural-network backstepping control of flexible-joint manipulators.

The package is a house of parts; each folder imports only the ones before it:

- ``core``: the compile policy, RK4, references, network bases, metrics;
- ``plants``: the single link, the n-link chain, what acts on them unknown to the controller;
- ``controllers``: one module per kind, the dispatch, a user's plugin;
- ``loops``: the closed loops (single link, chain, batched);
- ``io``: the experiment file (models, safe YAML, loading, ``--set``), the registry of
  controller kinds, traces, results, atomic files, provenance;
- ``sim``: an experiment file made into a loop and run (``simulate``), batches, warm-up;
- ``studies``: runs, sweeps, the tuner, the robust study, scenarios, collect;
- ``viz``: figures; ``cli``: the ``fjm`` command.

The numerical packages (core, plants, controllers, loops) know nothing of YAML, typer, HDF5
or matplotlib (``tests/test_house.py``). The Python API: ``fjm_cli.simulate``,
``fjm_cli.compare``, ``fjm_cli.sweep``, ``fjm_cli.read_trace``, ``fjm_cli.SimResult``, and
``fjm_cli.Param`` for a plugin's parameters.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

__all__ = [
    "Comparison", "Param", "SimResult", "__version__", "compare", "read_trace", "simulate",
    "sweep",
]  # fmt: skip

if TYPE_CHECKING:
    from fjm_cli.api import Comparison, compare, sweep
    from fjm_cli.controllers.plugin import Param
    from fjm_cli.io.result import SimResult
    from fjm_cli.io.trace import read_trace
    from fjm_cli.sim.simulation import simulate


def __dir__() -> list[str]:
    return sorted(__all__)


def __getattr__(name: str) -> Any:  # lazy: `import fjm_cli` loads neither numba nor pydantic
    if name == "simulate":
        from fjm_cli.sim.simulation import simulate

        return simulate
    if name in {"Comparison", "compare", "sweep"}:
        from fjm_cli import api

        return getattr(api, name)
    if name == "Param":
        from fjm_cli.controllers.plugin import Param

        return Param
    if name == "SimResult":
        from fjm_cli.io.result import SimResult

        return SimResult
    if name == "read_trace":
        from fjm_cli.io.trace import read_trace

        return read_trace
    raise AttributeError(name)
