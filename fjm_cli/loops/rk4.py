"""The one RK4 loop of every plant: plants are parts, chosen at compile time.

A plant family is a NamedTuple class of its loop model (``single_link.LoopModel``,
``chain.ChainModel``) with two compiled functions; ``loop(references, stage)`` makes the
family's compilation of the one loop below, in which the two are constants that numba inlines
(as the controller's parts are inlined into them):

- ``references(t, m, w) -> refs``: the reference at the RK4 stage times t, t + h/2, t + h,
  as ``refs[0]``, ``refs[1]``, ``refs[2]`` in whatever form the plant's stages take it (the
  single link: the values; the chain: rows of its scratch array, since code compiled without
  NRT cannot return an array);
- ``stage(s, k, t, t_step, z, r, m, c, u, w, st, dz, row, rec, acc, hold) -> hold``: dz/dt at
  stage s of step k (stage time t, the step's start t_step). Stage 0 also sets the actuator's
  once-per-step state (a rate limit) before the plant's rates, and makes the metrics pass and
  record row ``row`` (none if negative); it returns whether the actuator holds its torques over
  the step, which the later stages get as ``hold``.

The four stages are one call in a loop, so the closed loop is inlined and compiled once per
kind (it was twice, the first stage apart: the chain's kinds then compiled in 30-50 s).

What the loop does itself is the same for every plant: the step countdown of the recorder, the
tableau of ``fjm_cli.core.integrator``, and the divergence test. It is compiled without
reference counting (``fjm_cli.core.jit.jit_loop``), so nothing under it may allocate.

(An ``overload`` per part, as the controllers have, cost either a call per stage, 1.5x the
loop's time, or, inlined, a second type inference of everything below it: twice the compile
time of a chain kind. A closure over the parts would never hit numba's cache, whose key
pickles the closure's cells and with them a per-process id. So each family's loop is the one
function below with the family's parts as its globals: numba resolves globals at compile time,
and its cache tells the families apart by their argument types.)
"""

from __future__ import annotations

import types
from typing import Any, NamedTuple

from fjm_cli.core.integrator import N_STAGES, RK4_C, finish_step, stage_argument
from fjm_cli.core.jit import jit_loop
from fjm_cli.core.metrics import error_beyond

OK = 0
DIVERGED = 1  # a state beyond simulation.divergence_bound (or not finite)
ERROR_BOUND = 2  # |e1| beyond simulation.error_bound


class Stepping(NamedTuple):
    """How one call of ``run_steps`` steps and records."""

    dt: float  # [s]
    record_every: int
    row0: int  # the record row of rec[0] (a chunk of the run)
    ss_from: float  # start of the steady-state window [s]
    bound: float  # divergence bound of the state
    error_bound: float = float("inf")  # [rad] bound of the tracking error |e1|
    # observe step k_start only, without advancing (the final sample of a run): the loop's
    # own observe, so no second compilation of the parts under it
    observe_only: bool = False


def _part(*args: Any) -> Any:
    raise TypeError("the RK4 loop runs only as a plant family's loop (rk4.loop)")


# the names of the parts in _run_steps; each family's loop has its own (``loop``)
references = stage = _part


def _run_steps(z, k_start: int, k_stop: int, m, c, u, w, st: Stepping, rec, acc):
    """Advance z in place over steps k_start..k_stop-1 (t_k = k dt) with plant model
    ``m`` and controller ``c``. Step k = i record_every is recorded in row i - row0 of
    ``rec`` (a buffer for one chunk of the run).

    Returns (status, k): k is the number of completed steps. On divergence (a non-finite
    component, or one beyond ``bound``) z holds the offending state, reached at t = k dt; a
    tracking error beyond ``error_bound`` at t_k ends the run there (ERROR_BOUND, k). With
    ``st.observe_only`` step k_start is observed (metrics, record row) and z is left as it is.
    """
    # The RK4 stages use the tableau of fjm_cli.core.integrator (whose stage_state/combine
    # are the generic loops). Classical RK4 has only A[s, s-1] non-zero (checked on import
    # there), so each stage argument needs the previous stage alone (stage_argument); the
    # weighted sum of the stages is accumulated in zn as they come, and finish_step
    # completes it.
    nz = z.shape[0]
    dt, record_every, row0, bound = st.dt, st.record_every, st.row0, st.bound
    zs = w.zs
    # references() gives the reference at t, t + dt/2 and t + dt: the stage times of RK4_C
    assert RK4_C[1] == RK4_C[2] == 0.5 and RK4_C[3] == 1.0
    K0, Ks, zn = w.K[0], w.K[1], w.K[2]
    next_row = (k_start + record_every - 1) // record_every  # a countdown, not k % N
    next_k = next_row * record_every
    for k in range(k_start, k_stop):
        t = k * dt
        row = -1
        if k == next_k:
            row = next_row - row0
            next_row += 1
            next_k += record_every
        refs = references(t, m, w)
        hold = False
        prev = K0
        for s in range(N_STAGES):
            if s == 0:
                x, dz, r = z, K0, refs[0]
            else:
                stage_argument(s, dt, z, prev, zn, zs)
                x, dz = zs, Ks
                r = refs[1] if s < 3 else refs[2]
            hold = stage(s, k, t + RK4_C[s] * dt, t, x, r, m, c, u, w, st, dz, row, rec, acc, hold)
            if s == 0:
                if error_beyond(acc, st.error_bound):
                    return ERROR_BOUND, k
                if st.observe_only:
                    return OK, k
                for i in range(nz):
                    zn[i] = z[i]
            prev = dz
        if finish_step(dt, z, zn, Ks, bound):
            return DIVERGED, k + 1
    return OK, k_stop


def loop(references: Any, stage: Any) -> Any:
    """The RK4 loop compiled with these plant parts: ``_run_steps`` with them as its globals
    ``references`` and ``stage``."""
    names = dict(_run_steps.__globals__, references=references, stage=stage)
    fn = types.FunctionType(_run_steps.__code__, names, "run_steps")
    fn.__qualname__, fn.__doc__ = "run_steps", _run_steps.__doc__
    return jit_loop(fn)
