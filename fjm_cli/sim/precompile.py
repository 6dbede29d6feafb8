"""A kind's first compile in two processes: while this one types and compiles the loop, a
helper process compiles the loop's callees into the same numba cache, where this one then
finds them instead of compiling them itself.

numba compiles a loop's callees one by one as its typing reaches their calls, all in one
thread (under its compiler lock), so a first compile keeps one of the two cores busy. The
helper takes the callees in the opposite order, from the last the loop reaches to the first,
with the argument types recorded from a compile of the same kind (``plans.json``, written by
``make plans``): the two processes meet in the middle, and the loop's own compile (its typing,
lowering and LLVM) stays in this one.

Nothing here changes what is compiled. The helper compiles exactly what this process would:
a callee for compiled callers (without a Python wrapper: ``fjm_cli.core.jit.Dispatcher``),
under the flags it inherits inside the loop (no NRT: ``jit.loop_flags``; numba's cache key
holds no flags, and a callee with NRT made the chain CNN's loop 1.3x slower), for the same
sources (the cache folder is keyed on them, and the helper checks that it got the same one).
numba's cache writes each file whole (a temporary file, then a rename), and a callee the
helper has not finished is one this process compiles itself. A stale plan (types that no
longer occur) costs the helper's time only. tests/test_precompile.py compares the loop's
machine code with and without the helper's callees.

The helper starts only where a core would sit idle: a first compile in a process that is not
a pool worker (a sweep's or campaign's workers use both cores), and never with
``FJM_PRECOMPILE=0``. It stops when the compile it helps returns, after the callee it is on.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

PLANS = Path(__file__).with_name("plans.json")
FORMAT = 1
ROOT = str(Path(__file__).resolve().parents[2])  # what holds this fjm_cli, for the helpers


# ---- numba types as JSON (the ones fjm's callees take) ----------------------------------


def encode(t: Any) -> Any:
    """A numba type as JSON; a ValueError for a kind of type fjm's callees do not take."""
    from numba.core import types

    if isinstance(t, types.IntegerLiteral):
        return ["literal", t.literal_value]
    if isinstance(t, types.Boolean | types.Integer | types.Float):
        return str(t)
    if isinstance(t, types.Array):
        return ["array", encode(t.dtype), t.ndim, t.layout, not t.mutable, t.aligned]
    if isinstance(t, types.NamedUniTuple):
        return ["named-unituple", _class_name(t.instance_class), encode(t.dtype), t.count]
    if isinstance(t, types.NamedTuple):
        return ["named-tuple", _class_name(t.instance_class), [encode(x) for x in t.types]]
    if isinstance(t, types.UniTuple):
        return ["unituple", encode(t.dtype), t.count]
    if isinstance(t, types.Tuple):
        return ["tuple", [encode(x) for x in t.types]]
    raise ValueError(f"no JSON form for the numba type {t}")


def decode(obj: Any) -> Any:
    """The numba type of ``encode``'s JSON."""
    from numba.core import types

    if isinstance(obj, str):
        return types.boolean if obj == "bool" else getattr(types, obj)
    tag, *rest = obj
    if tag == "literal":
        return types.literal(rest[0])
    if tag == "array":
        dtype, ndim, layout, readonly, aligned = rest
        return types.Array(decode(dtype), ndim, layout, readonly=readonly, aligned=aligned)
    if tag == "named-unituple":
        return types.NamedUniTuple(decode(rest[1]), rest[2], _class(rest[0]))
    if tag == "named-tuple":
        return types.NamedTuple([decode(x) for x in rest[1]], _class(rest[0]))
    if tag == "unituple":
        return types.UniTuple(decode(rest[0]), rest[1])
    if tag == "tuple":
        return types.Tuple([decode(x) for x in rest[0]])
    raise ValueError(f"unknown type tag {tag!r}")


def _class_name(cls: type) -> str:
    if "<locals>" in cls.__qualname__:
        raise ValueError(f"{cls.__qualname__} is not importable")
    return f"{cls.__module__}:{cls.__qualname__}"


def _class(name: str) -> Any:
    module, _, qualname = name.partition(":")
    obj: Any = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj


# ---- the helper -------------------------------------------------------------------------

_helper: tuple[str, subprocess.Popen] | None = None  # the kind it helps, the process
ALONE = False  # a pool worker that runs alone (``fjm warm KIND``): a core is free


def _wanted(name: str) -> bool:
    import multiprocessing

    if os.environ.get("FJM_PRECOMPILE", "1") == "0" or (os.cpu_count() or 1) < 2:
        return False
    if multiprocessing.parent_process() is not None and not ALONE:  # the cores are in use
        return False
    return name in _plans()


@functools.cache
def _plans() -> dict[str, list]:
    try:
        data = json.loads(PLANS.read_text())
    except (OSError, ValueError):
        return {}
    return data.get("kinds", {}) if data.get("format") == FORMAT else {}


def start(name: str) -> subprocess.Popen | None:
    """The helper for the kind ``name`` (``fjm warm``'s names: ``neural``, ``chain-pd``), started
    if it has a plan and a core is free, or the one already helping it."""
    global _helper
    if _helper is not None and _helper[0] == name and _helper[1].poll() is None:
        return _helper[1]
    if not _wanted(name):
        return None
    from fjm_cli.core.cache_key import cache_dir

    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (ROOT, env.get("PYTHONPATH")) if p)
    cmd = [sys.executable, "-m", "fjm_cli.sim.precompile", "help", name, str(cache_dir()),
           str(os.getpid())]  # fmt: skip
    try:
        proc = subprocess.Popen(
            cmd, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL, start_new_session=True,
        )  # fmt: skip
    except OSError:
        return None
    _helper = (name, proc)
    return proc


def ahead(exp: Any) -> None:
    """Start the helper of ``exp``'s loop when its first compile lies ahead, as early as a
    command knows the experiment: before this process imports numba (``fjm run``)."""
    from fjm_cli.sim import notice

    if not notice.marker(exp).exists():
        from fjm_cli.sim.warm import short_name

        start(short_name(notice.loop_name(exp)))


def stop(proc: subprocess.Popen | None) -> None:
    """Ask the helper to stop after the callee it is compiling (never in the middle of a
    cache write); this process does not wait for it."""
    if proc is not None and proc.poll() is None:
        with contextlib.suppress(OSError):
            proc.send_signal(signal.SIGTERM)


@contextlib.contextmanager
def helping(name: str) -> Iterator[None]:
    """The helper for ``name`` around the block that compiles it."""
    proc = start(name)
    try:
        yield
    finally:
        stop(proc)


def help_compile(name: str, cache: str, parent: int) -> int:
    """The helper's work: compile the plan of ``name`` backwards, each callee for compiled
    callers, while ``parent`` lives and no SIGTERM came. The number compiled."""
    stopping = False

    def on_term(signum: int, frame: Any) -> None:
        nonlocal stopping
        stopping = True

    signal.signal(signal.SIGTERM, on_term)
    from fjm_cli.core import jit

    if str(jit.cache_dir()) != cache or not jit.NUMBA_CHECKED:
        return 0  # other sources than the parent's, or a numba Dispatcher was not checked on
    from numba.core.targetconfig import ConfigStack

    done = 0
    jit._compiling.depth = 1  # as a callee typed inside its caller: no Python wrapper
    with ConfigStack().enter(jit.loop_flags()):  # and with the flags it inherits (no NRT)
        for module, attr, sig in reversed(_plans().get(name, [])):
            if stopping or os.getppid() != parent:
                break
            done += _compile(module, attr, sig)
    return done


def _compile(module: str, attr: str, sig: list) -> int:
    """Compile one callee of a plan (1), or skip it (0: compiled, or a stale entry)."""
    from fjm_cli.core import jit

    try:
        disp = getattr(importlib.import_module(module), attr)
        args = tuple(decode(t) for t in sig)
    except (ImportError, AttributeError, ValueError):
        return 0  # a stale plan: the parent compiles what it needs
    if not isinstance(disp, jit.Dispatcher) or args in disp.overloads:
        return 0
    try:
        disp.compile(args)
    except Exception:  # a stale plan: types that a changed function no longer takes
        return 0
    return 1


# ---- recording the plans ----------------------------------------------------------------


def record_one(name: str) -> list[list]:
    """The callees that a first compile of ``name`` compiles for compiled callers, in the
    order their compiles end: [module, attribute, argument types]. Run it with a fresh cache."""
    from numba.core import event

    from fjm_cli.core import jit
    from fjm_cli.sim import warm

    plan: list[list] = []
    depth = 0

    class Record(event.Listener):
        def on_start(self, ev: event.Event) -> None:
            nonlocal depth
            depth += 1

        def on_end(self, ev: event.Event) -> None:
            nonlocal depth
            depth -= 1
            disp = ev.data["dispatcher"]
            if depth == 0 or not isinstance(disp, jit.Dispatcher):
                return
            module = sys.modules[disp.py_func.__module__]
            attr = next((k for k, v in vars(module).items() if v is disp), None)
            try:
                sig = [encode(t) for t in ev.data["args"]]
            except ValueError:
                return
            if attr is None or tuple(decode(t) for t in sig) != tuple(ev.data["args"]):
                return
            entry = [module.__name__, attr, sig]
            if entry not in plan:
                plan.append(entry)

    with event.install_listener("numba:compile", Record()):
        warm.compile_kind(name)
    return plan


def record(names: list[str], jobs: int = 2) -> dict[str, list]:
    """The plan of each kind, each recorded in its own process with its own fresh cache."""
    import tempfile
    from concurrent.futures import ThreadPoolExecutor

    def one(name: str) -> list:
        with tempfile.TemporaryDirectory(prefix="fjm-plan-") as cache:
            env = {**os.environ, "FJM_CACHE_DIR": cache, "FJM_PRECOMPILE": "0",
                   "PYTHONPATH": ROOT}  # fmt: skip
            cmd = [sys.executable, "-m", "fjm_cli.sim.precompile", "record-one", name]
            out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
        return json.loads(out.stdout.splitlines()[-1])

    from fjm_cli.sim.warm import short_name

    with ThreadPoolExecutor(jobs) as pool:
        return dict(zip(map(short_name, names), pool.map(one, names), strict=True))


def write(plans: dict[str, list]) -> None:
    """plans.json (one callee per line), written whole: a temporary file, then a rename."""
    from numba import __version__ as numba_version

    from fjm_cli.io.atomic import write_text

    kinds = ",\n".join(
        f"  {json.dumps(name)}: [\n" + ",\n".join(f"   {json.dumps(e)}" for e in plan) + "\n  ]"
        for name, plan in sorted(plans.items())
    )
    head = f'{{\n "format": {FORMAT},\n "numba": {json.dumps(numba_version)},\n "kinds": {{\n'
    write_text(PLANS, head + kinds + "\n }\n}\n")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["help"] and len(argv) == 4:
        help_compile(argv[1], argv[2], int(argv[3]))
        return 0
    if argv[:1] == ["record-one"] and len(argv) == 2:
        print(json.dumps(record_one(argv[1])))
        return 0
    if argv[:1] == ["record"]:
        from fjm_cli.sim import warm

        # the scalar kinds: a batched loop is one function, its callees inlined into it
        names = [n for n in warm.select(argv[1:]) if n in warm.KINDS]
        plans = record(names)
        write({**_plans(), **plans})
        for name, plan in plans.items():
            print(f"{name}: {len(plan)} callees")
        print(f"wrote {PLANS}")
        return 0
    print("usage: python -m fjm_cli.sim.precompile record [KIND ...]", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
