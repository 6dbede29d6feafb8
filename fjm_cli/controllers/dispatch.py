"""The dispatch of controller parts: each kind is a NamedTuple class with two functions.

- ``control(c, t, z, xm, r, dz) -> tau_cmd``: the commanded torque from the measured state
  ``xm`` and the reference derivatives ``r``; writes the rate of the controller's own states
  ``z[4:4 + n]`` into ``dz[4:4 + n]``.
- ``record(c, t, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col)``: the controller's
  signals (``signals(c)``, in order) into ``rec[row, col:]``; ``p`` holds the true plant
  parameters.

A kind's module calls ``register`` once; the loop (``fjm_cli.loops``) is written once and
numba compiles one specialisation per kind, resolved at compile time by the overloads below
(numba ``overload``), so no kind costs another speed and an unregistered type is an error at
compile time, never tau = 0.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

from numba.extending import overload

from fjm_cli.core.jit import jit_inline

_CONTROL: dict[type, Any] = {}
_RECORD: dict[type, Any] = {}
_SIGNALS: dict[type, tuple[tuple[str, str], ...]] = {}
_STATE_SIZE: dict[type, Callable[[Any], int] | int] = {}
_TIMED: set[type] = set()  # kinds whose control and record take the time (plugins)


def register(
    cls: type,
    control: Any,
    record: Any,
    signals: tuple[tuple[str, str], ...],
    state_size: Callable[[Any], int] | int = 0,
    timed: bool = False,
) -> None:
    """Make ``cls`` a controller kind: ``control(c, [t,] z, xm, r, dz)`` and
    ``record(c, [t,] z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col)`` (compiled),
    its signals, and the size of its state (a number or a function of the instance)."""
    _CONTROL[cls], _RECORD[cls], _SIGNALS[cls], _STATE_SIZE[cls] = (
        control,
        record,
        signals,
        state_size,
    )
    if timed:
        _TIMED.add(cls)


def signals(c: NamedTuple) -> tuple[tuple[str, str], ...]:
    """The controller's recorded signals (name, unit), in record order."""
    return _SIGNALS[type(c)]


def state_size(c: NamedTuple) -> int:
    """Length of the controller's share of the closed-loop state."""
    size = _STATE_SIZE[type(c)]
    return size(c) if callable(size) else size


def control(c, t, z, xm, r, dz):
    """The commanded torque at time t; writes the controller's state rates. In compiled code
    the overload below resolves the kind at compile time; from Python (or with
    NUMBA_DISABLE_JIT) this dispatches on the type."""
    if type(c) in _TIMED:
        return _CONTROL[type(c)](c, t, z, xm, r, dz)
    return _CONTROL[type(c)](c, z, xm, r, dz)


def record(c, t, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col):
    """The controller's recorded signals into rec[row, col:]."""
    if type(c) in _TIMED:
        _RECORD[type(c)](c, t, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col)
    else:
        _RECORD[type(c)](c, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col)


def register_plugin(pl) -> None:
    """Add a loaded plugin (``fjm_cli.controllers.plugin``) to the dispatch: its state is
    z[4:4 + n], its signals are written after the common ones."""
    n, ns = pl.state_size, len(pl.signals)
    torque, rate, sig = pl.torque, pl.state_rate, pl.signal_fn

    if n > 0:

        def plugin_control(c, t, z, xm, r, dz):
            rate(c.p, c.plant, xm, r, t, z[4 : 4 + n], dz[4 : 4 + n])
            return torque(c.p, c.plant, xm, r, t, z[4 : 4 + n])
    else:

        def plugin_control(c, t, z, xm, r, dz):
            return torque(c.p, c.plant, xm, r, t, z[4:4])

    if ns > 0:

        def plugin_record(c, t, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col):
            sig(c.p, c.plant, xm, r, t, z[4 : 4 + n], rec[row, col : col + ns])
    else:

        def plugin_record(c, t, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col):
            pass

    register(
        pl.ctl_cls, jit_inline(plugin_control), jit_inline(plugin_record), pl.signals, n,
        timed=True,
    )  # fmt: skip


def _kind(c) -> type:
    cls = getattr(c, "instance_class", None)
    if cls not in _CONTROL:
        raise TypeError(f"not a controller: {c}")
    return cls


@overload(control, inline="always")
def _control_impl(c, t, z, xm, r, dz):
    cls = _kind(c)
    fn = _CONTROL[cls]
    if cls in _TIMED:

        def timed(c, t, z, xm, r, dz):
            return fn(c, t, z, xm, r, dz)

        return timed

    def impl(c, t, z, xm, r, dz):
        return fn(c, z, xm, r, dz)

    return impl


@overload(record, inline="always")
def _record_impl(c, t, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col):
    cls = _kind(c)
    fn = _RECORD[cls]
    if cls in _TIMED:

        def timed(c, t, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col):
            fn(c, t, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col)

        return timed

    def impl(c, t, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col):
        fn(c, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col)

    return impl
