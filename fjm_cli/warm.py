"""Compile every shipped kind into numba's cache, so that no first run waits for the compiler.

``python -m fjm_cli.warm`` (``make install`` runs it) runs a few steps of one experiment per
plant and controller kind, and a small batch of the batched loop, each in its own process
(two at a time). The cache is keyed on the core sources (``fjm_cli._jit``), so the compiled
code is never stale: an edit of a core file compiles afresh at the next run. Prints the
compile time of each kind.
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

# one experiment per compiled specialisation of a loop (the network kind is a runtime switch),
# from the registry of kinds: every kind with a ``warm`` section, on each plant it runs on
LINK = {"mass": 1.0, "length": 1.0, "com_distance": 0.5, "inertia": 0.1, "stiffness": 100.0,
        "motor_inertia": 0.5}  # fmt: skip


def _kinds() -> dict[str, dict]:
    from fjm_cli.kinds import KINDS as REGISTRY

    out: dict[str, dict] = {}
    for name, kind in REGISTRY.items():
        if kind.warm is None:
            continue
        out[f"single-link {name}"] = {"controller": {"kind": name, **kind.warm}}
    for name, kind in REGISTRY.items():
        if kind.warm is not None and kind.build_chain is not None:
            out[f"chain {name}"] = {
                "plant": {"kind": "chain", "links": [LINK, LINK]},
                "controller": {"kind": name, **kind.warm},
            }
    return out


KINDS: dict[str, dict] = _kinds()
BATCH = "batched loop (single-link neural)"


def compile_kind(name: str) -> tuple[str, float]:
    """(name, seconds) of the first run of ``name``: its compile time, or its cache load."""
    t0 = time.perf_counter()
    sim = {"dt": 1e-3, "duration": 0.003, "steady_state_from": 0.0, "record_every": 1}
    if name == BATCH:
        from fjm_cli.batch import run_batch
        from fjm_cli.config import validate

        run_batch([validate({"name": f"p{i}", "simulation": sim}) for i in range(2)])
    else:
        from fjm_cli.simulation import simulate

        simulate({**KINDS[name], "simulation": sim})
    return name, time.perf_counter() - t0


def warm(jobs: int = 2, names: list[str] | None = None) -> dict[str, float]:
    """Compile (or load) every kind, ``jobs`` processes at a time; seconds per kind."""
    names = names or [*KINDS, BATCH]
    with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn")) as pool:
        return dict(pool.map(compile_kind, names))


def main() -> None:
    from fjm_cli import _jit  # (only its cache folder: warm defines no compiled function)

    jobs = min(2, os.cpu_count() or 1)
    print(f"fjm: compiling every kind into {_jit.cache_dir()} ({jobs} at a time)", flush=True)
    t0 = time.perf_counter()
    for name, s in warm(jobs).items():
        print(f"  {name}: {s:.1f} s")
    print(f"fjm: compiled in {time.perf_counter() - t0:.0f} s; first runs now load the cache")


if __name__ == "__main__":
    sys.exit(main())
