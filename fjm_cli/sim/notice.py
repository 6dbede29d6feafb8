"""Say it when a loop compiles: "compiling the single-link neural loop (once, about 10 s)" on
stderr before a first run compiles (with a spinner on a terminal), and nothing once the
compiled loop is in the cache. A marker file per loop in the cache folder (which is keyed on
the core sources, ``fjm_cli.core.jit``) records that it was compiled there."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from pathlib import Path

# typical compile times [s] (``fjm warm`` prints them): about twice the first compiles measured
# in fresh caches, one process per kind, on 2026-12-24 on the development VM (docs/speed.md,
# "Less to compile per kind": single-link kinds 2.6-6.5 s, chain kinds 5.7-11.8 s; make bench:
# batched loops 3.9-9.0 s single-link and 6.8-10.0 s chain), to 5 s; the plugin's is a guess
ABOUT = {
    "single-link neural": 10, "single-link model-neural": 15, "single-link exact": 5,
    "single-link pd": 5, "single-link none": 5, "single-link plugin": 15,
    "chain neural": 20, "chain model-neural": 25, "chain pd": 15, "chain none": 15,
    "batched-neural": 10, "batched-model-neural": 20, "batched-pd": 10, "batched-exact": 10,
    "batched-none": 10, "batched-chain-neural": 20, "batched-chain-model-neural": 20,
    "batched-chain-pd": 20, "batched-chain-none": 15,
}  # fmt: skip
ENABLED = True  # pool workers turn it off: the parent says it once


def loop_name(exp) -> str:
    """The compiled loop an experiment runs, by the names of ``fjm warm``."""
    return f"{'chain' if exp.is_chain else 'single-link'} {exp.controller.kind}"


def marker(exp) -> Path:
    from fjm_cli.core.cache_key import cache_dir  # (without numba)

    tag = loop_name(exp).replace(" ", "-")
    sha = getattr(exp.controller, "sha256", None)
    return cache_dir() / f"compiled-{tag}{'-' + sha[:16] if sha else ''}"


@contextlib.contextmanager
def compiling(exp) -> Iterator[None]:
    """Around an experiment's first chunk of steps: announce a compile the cache does not
    hold yet, and mark it compiled when the chunk returns."""
    mark = marker(exp)
    name = loop_name(exp)
    about = ABOUT.get(name)
    text = f"compiling the {name} loop (once{f', about {about} s' if about else ''})"
    if mark.exists():  # numba's cache may still miss (another checkout, a new mtime)
        with _said_if_compiled(text):
            yield
        return
    from fjm_cli.sim.precompile import helping
    from fjm_cli.sim.warm import short_name

    with helping(short_name(name)):
        if ENABLED and sys.stderr.isatty() and not os.environ.get("CI"):
            from rich.console import Console

            with Console(stderr=True).status(text):
                yield
        else:
            if ENABLED:
                print(f"fjm: {text}", file=sys.stderr, flush=True)
            yield
    with contextlib.suppress(OSError):
        mark.parent.mkdir(parents=True, exist_ok=True)
        mark.touch()


@contextlib.contextmanager
def _said_if_compiled(text: str) -> Iterator[None]:
    """Say ``text`` on stderr when numba starts a compile inside the block, once. fjm's
    markers are keyed on the core sources' content, numba's cache files on each source's path
    and modification time: a checkout elsewhere finds the marker, and compiles."""
    from numba.core import event

    said = False

    class Say(event.Listener):
        def on_start(self, ev: event.Event) -> None:
            nonlocal said
            if ENABLED and not said:
                said = True
                print(f"fjm: {text}", file=sys.stderr, flush=True)

        def on_end(self, ev: event.Event) -> None:
            pass

    with event.install_listener("numba:compile", Say()):
        yield


def batch_name(exp) -> str:
    """The batched loop that runs ``exp`` in a batch, by ``fjm warm``'s names: one per plant
    family and law (``batched-neural``, ``batched-chain-pd``, ...)."""
    return f"batched-{'chain-' if exp.is_chain else ''}{exp.controller.kind}"


def batch_marker(name: str) -> Path:
    """The marker of the batched loop ``name`` (``batch_name``)."""
    from fjm_cli.core.cache_key import cache_dir

    return cache_dir() / f"compiled-{name}"


def announce(exp, batched: bool) -> None:
    """Before a sweep's workers start (they do not speak): on a terminal, say which loop they
    compile first when the cache does not hold it yet, and that ``fjm warm`` does it ahead."""
    if not (ENABLED and sys.stderr.isatty() and not os.environ.get("CI")):
        return
    name, mark = loop_name(exp), marker(exp)
    if batched:
        from fjm_cli.sim.batch import batch_key

        if batch_key(exp) is not None:
            name = batch_name(exp)
            mark = batch_marker(name)
    if mark.exists():
        return
    about = ABOUT.get(name)
    when = f"once, about {about} s" if about else "once"
    text = f"the workers compile the {name} loop first ({when}; fjm warm compiles every loop ahead)"
    print(f"fjm: {text}", file=sys.stderr, flush=True)
