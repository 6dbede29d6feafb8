"""Compile every shipped kind into numba's cache, so that no first run waits for the compiler.

``python -m fjm_cli.sim.warm`` (``make install`` runs it) runs a few steps of one experiment per
plant and controller kind, and a small batch of each batched loop, each in its own process
(two at a time). The cache is keyed on the core sources (``fjm_cli.core.jit``), so the compiled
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
    from fjm_cli.io.kinds import KINDS as REGISTRY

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
# the batched loops, one per law (``loops.batched.batch_runs``, ``loops.batched_chain.
# chain_batch_runs``; tests/test_batch.py checks the lists): {name: short name}, and the short
# names of their two families, which name every loop of the family
BATCH_LAWS = ("neural", "model-neural", "pd", "exact", "none")
CHAIN_BATCH_LAWS = ("neural", "model-neural", "pd", "none")
FAMILIES = {
    "batched": [f"batched loop (single link, {law})" for law in BATCH_LAWS],
    "batched-chain": [f"batched loop (chain, {law})" for law in CHAIN_BATCH_LAWS],
}
# each batched loop: its short name, and the scalar kind whose experiment it runs in a batch
_BATCHED = {
    **{f"batched loop (single link, {law})": (f"batched-{law}", f"single-link {law}")
       for law in BATCH_LAWS},
    **{f"batched loop (chain, {law})": (f"batched-chain-{law}", f"chain {law}")
       for law in CHAIN_BATCH_LAWS},
}  # fmt: skip
BATCHES = {name: short for name, (short, _) in _BATCHED.items()}


SIM = {"dt": 1e-3, "duration": 0.003, "steady_state_from": 0.0, "record_every": 1}


def _experiment(name: str):
    """The experiment that a first run of the scalar kind ``name`` runs."""
    from fjm_cli.io.config import validate

    return validate({**KINDS[name], "simulation": SIM})


def _marker(name: str):
    """The file that says the cache holds ``name`` compiled (``fjm_cli.sim.notice``'s)."""
    from fjm_cli.sim import notice

    if name in BATCHES:
        return notice.batch_marker(BATCHES[name])
    return notice.marker(_experiment(name))


def compile_kind(name: str) -> tuple[str, float, bool]:
    """(name, seconds, compiled) of the first run of ``name``: its compile time, or its cache
    load, and whether numba compiled anything (its "numba:compile" event fires on a cache miss
    only: fjm's markers can say "compiled" where numba's cache, keyed on each source's path and
    modification time, misses, as in another checkout of the same sources)."""
    if name in KINDS:
        from fjm_cli.sim import precompile

        precompile.ahead(_experiment(name))  # (before numba loads here)
    from numba.core import event

    with event.install_recorder("numba:compile") as compiles:
        seconds = _first_run(name)
    return name, seconds, bool(compiles.buffer)


def _first_run(name: str) -> float:
    """The seconds of a first run of ``name`` in this process."""
    from fjm_cli.sim import notice

    notice.ENABLED = False  # fjm warm says what it compiles
    t0 = time.perf_counter()
    if name in BATCHES:
        from fjm_cli.io.config import validate
        from fjm_cli.sim.batch import batch_key, run_batch

        scalar = KINDS[_BATCHED[name][1]]
        exps = [validate({**scalar, "name": f"p{i}", "simulation": SIM}) for i in range(2)]
        assert batch_key(exps[0]) is not None, f"{name}: its experiment does not batch"
        run_batch(exps)
    else:
        from fjm_cli.sim.simulation import simulate

        simulate(_experiment(name))
    return time.perf_counter() - t0


def _alone() -> None:
    from fjm_cli.sim import precompile

    precompile.ALONE = True


def warm(jobs: int = 2, names: list[str] | None = None) -> dict[str, float]:
    """Compile (or load) every kind, ``jobs`` processes at a time; seconds per kind."""
    return {name: s for name, (s, _) in _warm(jobs, names).items()}


def _warm(jobs: int, names: list[str] | None) -> dict[str, tuple[float, bool]]:
    """{name: (seconds, compiled)} of every kind, ``jobs`` processes at a time."""
    names = names or [*KINDS, *BATCHES]
    # one kind: its worker may start a helper process for the idle core (sim.precompile)
    alone = {"initializer": _alone} if len(names) == 1 else {}
    with ProcessPoolExecutor(jobs, mp_context=get_context("spawn"), **alone) as pool:
        return {name: (s, compiled) for name, s, compiled in pool.map(compile_kind, names)}


def short_name(name: str) -> str:
    """``single-link neural`` -> ``neural``, ``chain pd`` -> ``chain-pd``, the batched loops
    -> ``batched-neural``, ``batched-chain-pd``, ...: the names ``fjm warm`` takes (and
    ``batched`` and ``batched-chain`` for each family's)."""
    if name in BATCHES:
        return BATCHES[name]
    plant, _, kind = name.partition(" ")
    return kind if plant == "single-link" else f"chain-{kind}"


def select(wanted: list[str]) -> list[str]:
    """The kinds named by ``wanted`` (short names); all for none. A ValueError names an
    unknown one and lists the known."""
    every = [*KINDS, *BATCHES]
    if not wanted:
        return every
    by_short = {short_name(n): [n] for n in every} | FAMILIES
    bad = [w for w in wanted if w not in by_short]
    if bad:
        raise ValueError(f"unknown kind {bad[0]!r}; choose from {', '.join(by_short)}")
    return list(dict.fromkeys(n for w in wanted for n in by_short[w]))


def run(names: list[str], jobs: int = 2, out=print) -> dict[str, float]:
    from fjm_cli.core.cache_key import cache_dir  # (warm compiles nothing here)

    jobs = min(jobs, os.cpu_count() or 1)
    every = len(names) == len(KINDS) + len(BATCHES)
    what = "every kind" if every else ", ".join(map(short_name, names))
    cached = {n for n in names if _marker(n).exists()}
    todo = len(names) - len(cached)
    if todo == 0:
        verb = f"loading {what} from"
    elif not cached:
        verb = f"compiling {what} into"
    else:
        verb = f"{what}: compiling {todo}, loading {len(cached)}, in"
    out(f"fjm: {verb} {cache_dir()} ({jobs} at a time)")
    t0 = time.perf_counter()
    done = _warm(jobs, names)
    for name, (s, compiled) in done.items():
        how = "" if compiled else " (loaded from the cache)"
        if compiled and name in cached:  # fjm's marker was there, numba's cache missed
            how = " (compiled: numba's cache did not hold it for these source files)"
        out(f"  {short_name(name)}: {s:.1f} s{how}")
    out(f"fjm: ready in {time.perf_counter() - t0:.0f} s; first runs now load the cache")
    return {name: s for name, (s, _) in done.items()}


def main() -> None:
    import argparse

    ap = argparse.ArgumentParser(
        prog="python -m fjm_cli.sim.warm",
        description="Compile fjm's loops into numba's cache, so that no first run waits for the "
        "compiler (the same as fjm warm).",
    )
    ap.add_argument(
        "kinds", nargs="*", help="short names, e.g. neural chain-pd batched; all if none"
    )
    a = ap.parse_args()
    try:
        names = select(a.kinds)
    except ValueError as err:
        ap.error(str(err))
    run(names, out=lambda text: print(text, flush=True))


if __name__ == "__main__":
    sys.exit(main())
