"""Many sweep points of the n-link chain in one loop: no control, the paper's controller per
joint (``controllers.chain.NeuralChainCtl``), the PD with rigid-model feed-forward
(``PDChainCtl``) or model-neural per joint (``ModelNeuralChainCtl``), vectorised across points.

The chain's family of the batched loop (``loops.batched.batch_loop``): the same RK4 skeleton,
lane bookkeeping and compaction as the single link, with the chain's parts below. A batch holds
B experiments with the same number of links, controller kind and network size, dt and number of
steps, sine terms per joint, kinds of time-varying link parameters and of disturbance torques,
with or without per-step random signals; every link parameter, gain, reference, bound and torque
limit may differ, and each point draws its own random signals. The state is Z[i, b] with the
layout of ``loops.chain`` (joint i's q, q', theta, theta' at rows 4i..4i+3, then each joint's
W1, W2, W3, alpha_hat).

Every operation of ``loops.chain.chain_loop_rhs`` (``chain_measure``, the controller, the
saturation, ``chain_params_at`` and ``plants.chain.chain_rhs``) is written as a loop over the
points b in the same order of floating-point operations, so that each point's result equals its
scalar run to the last bit (``tests/test_batch.py``). The paper's law per joint is the single
link's batched law (``loops.batched.batch_neural``) on the joint's measured state and its own
network states. The chain's sines and cosines have loops of their own (libm calls), so that the
arithmetic around them vectorises. The PD's jets of the inverse dynamics are computed a lane at
a time (once for all when every point has the same references and links); model-neural calls
``controllers.model_neural_steps`` itself for each point. Friction, a rate limit and frozen
weights run scalar (``sim.batch.batch_key`` refuses them).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from fjm_cli.controllers.backstepping import Gains
from fjm_cli.controllers.chain import jet_mul, jet_sincos
from fjm_cli.controllers.model_neural import model_neural_steps
from fjm_cli.core import metrics as mt
from fjm_cli.core.jit import jit_batch_part, jit_inline
from fjm_cli.core.trig import LIMIT, cos_fixup, sin_fixup, sincos_core
from fjm_cli.loops.batched import (
    E1,
    LAW,
    MODEL_NEURAL,
    N_TMP,
    NEURAL,
    NONE,
    OK,
    PD,
    TAU,
    TRIG,
    batch_accumulate,
    batch_basis,
    batch_loops,
    batch_neural,
    batch_term,
    stop_lane,
    term_sines,
)
from fjm_cli.loops.rk4 import ERROR_BOUND
from fjm_cli.plants import chain as ch
from fjm_cli.plants.uncertainty import STEP


class ChainBatchParams(NamedTuple):
    """Per-point parameters, the points as the last axis unless said otherwise. The
    controller's fields have the names that ``loops.batched.batch_neural`` reads."""

    links: np.ndarray  # (6, n, B) the link parameters, rows of ``plants.chain.LINK_FIELDS``
    gravity: np.ndarray
    mu: np.ndarray  # (n, n, B) ``plants.chain.coefficients`` of the links
    beta: np.ndarray  # (n, B)
    k1: np.ndarray
    k2: np.ndarray
    k3: np.ndarray
    k4: np.ndarray
    gamma1: np.ndarray
    gamma2: np.ndarray
    gamma3: np.ndarray
    leakage: np.ndarray
    eta: np.ndarray
    alpha_min: np.ndarray
    floor_rate: np.ndarray
    law: int  # NEURAL, PD or NONE
    kp: np.ndarray  # (B,) PD: [N m/rad]
    kd: np.ndarray  # (B,) PD: [N m s/rad]
    pd_shared: bool  # PD: the same references and links everywhere: the jets once, point 0
    net_kind: int
    order: int
    nb: int
    centers: np.ndarray  # (nb, 4, B) RBF centres; (0, 4, B) for Chebyshev
    width: np.ndarray  # (B,) RBF width
    amp: np.ndarray  # (m, B) every joint's sine terms, joint i's at rows ref_start[i]..
    freq: np.ndarray
    phase: np.ndarray
    rot_s: np.ndarray  # (m, B) sin(w dt / 2)
    rot_c: np.ndarray  # (m, B) cos(w dt / 2)
    ref_start: np.ndarray  # (n + 1,) int64, shared
    offset: np.ndarray  # (n, B)
    shared_ref: bool  # every point has the same references: evaluated once, for point 0
    dist_joint: np.ndarray  # (r,) int64: the joint of each torque term
    dist_ch: np.ndarray  # (r,) int64: its channel (0 link, 1 motor)
    dist_kind: np.ndarray  # (r,) int64: SINE or STEP
    dist_abc: np.ndarray  # (r, 3, B) its a, b, c per point [N m]
    mn_D0: np.ndarray  # (n, B) MODEL_NEURAL: M_ii(0) of the nominal model [kg m^2]
    mn_gb: np.ndarray  # (n, B) g beta_j of the nominal model [N m]
    mn_scales: np.ndarray  # (4, B) the networks' input scales
    sigma: np.ndarray  # (B,) MODEL_NEURAL: the weights' leakage
    tf: np.ndarray  # (B,) the residual filters' time constant [s]
    adapt_J: np.ndarray  # (B,) 1.0: the motor inertia adapts
    J_gain: np.ndarray
    J_min: np.ndarray
    J_max: np.ndarray
    term_which: np.ndarray  # (p,) int64: the link parameter of each time-varying term
    term_link: np.ndarray  # (p,) int64: its link
    term_kind: np.ndarray  # (p,) int64: DRIFT, STEP or RAMP
    term_abc: np.ndarray  # (p, 3, B) its a, b, c per point
    held: bool  # every point draws per-step random signals (noise, random torques): W.H
    max_torque: np.ndarray  # (n, B) [N m] (inf: no limit)
    ss_from: np.ndarray
    bound: np.ndarray
    error_bound: np.ndarray  # (B,) [rad] bound of every joint's |e1| (inf: none)


class ChainBatchWork(NamedTuple):
    """Scratch of the chain's batched loop; the fields up to ``kept`` are those the loop
    skeleton and ``batched.compact`` read."""

    K0: np.ndarray  # (nz, B)
    Ks: np.ndarray
    zn: np.ndarray
    zs: np.ndarray
    R: np.ndarray  # (3, n, 5, B) every joint's reference at t, t + dt/2, t + dt
    phi: np.ndarray  # (nb, B) a joint's basis
    tmp: np.ndarray  # (N_TMP, B) a joint's law (``batched`` rows)
    active: np.ndarray  # (B,) 1 while the point is advanced
    status: np.ndarray  # (B,) int64
    steps: np.ndarray  # (B,) int64
    acc: np.ndarray  # (n, N_ACC, B) each joint's metrics
    bad: np.ndarray  # (B,)
    kept: np.ndarray  # (nz, B)
    xm: np.ndarray  # (4n, B) the measured state
    xj: np.ndarray  # (4, B) one joint's
    tau: np.ndarray  # (n, B) the applied torques
    d_link: np.ndarray  # (n, B) the torques besides springs, gravity and motors
    d_motor: np.ndarray
    M: np.ndarray  # (n, n, B) M(q), then its L D L' factors
    h: np.ndarray  # (n, B) C q' + g, then the right-hand side, then q''
    ph: np.ndarray  # (n, B) absolute angles
    dph: np.ndarray  # (n, B) absolute rates
    sn: np.ndarray  # (n, B) sin of the absolute angles
    sd: np.ndarray  # (n, n, B) sin and cos of their differences (j < k)
    cd: np.ndarray
    links: np.ndarray  # (6, n, B) the links in effect (time-varying terms applied)
    mu: np.ndarray  # (n, n, B) and their coefficients
    beta: np.ndarray  # (n, B)
    jets: np.ndarray  # (4, n, 3, B) PD: ``controllers.chain.inverse_dynamics_jets``'s
    H: np.ndarray  # (rows, 6n, B) the held signals of steps k_start.. (``HeldStream`` columns)
    a0: np.ndarray  # (4n, B) MODEL_NEURAL: the nominal model's rates at the measured state
    U: np.ndarray  # (4, B) a joint's network inputs
    phin: np.ndarray  # (n, nb, B) each joint's basis
    jl: np.ndarray  # (N_JL, n, B) the law's values per joint
    cn: np.ndarray  # (n, B) cos of the absolute angles
    zero: np.ndarray  # (n, B) zeros: no torque in the nominal model's prediction


# ChainBatchParams fields shared by every point
SHARED = frozenset({"law", "net_kind", "order", "nb", "ref_start", "shared_ref", "dist_joint",
                    "dist_ch", "dist_kind", "pd_shared", "term_which", "term_link",
                    "term_kind", "held"})  # fmt: skip


@jit_inline
def chain_batch_references(t: float, P: ChainBatchParams, R: np.ndarray, stages: bool) -> None:
    """R[s, i, d, b]: ``loops.chain.stage_references`` (sine terms) per point (``stages``),
    else R[0] only (the same first stage)."""
    B = np.uint64(1 if P.shared_ref else R.shape[3])
    n = R.shape[1]
    for i in range(n):
        for s in range(3):
            for b in range(B):
                R[s, i, 0, b] = P.offset[i, b]
                for d in range(1, 5):
                    R[s, i, d, b] = 0.0
        for r in range(P.ref_start[i], P.ref_start[i + 1]):
            for b in range(B):  # reference.reference_stages and _add_sine
                a, w, ph = P.amp[r, b], P.freq[r, b], P.phase[r, b]
                s0, c0 = np.sin(w * t + ph), np.cos(w * t + ph)
                sr, cr = P.rot_s[r, b], P.rot_c[r, b]
                s1, c1 = s0 * cr + c0 * sr, c0 * cr - s0 * sr
                s2, c2 = s1 * cr + c1 * sr, c1 * cr - s1 * sr
                w2 = w * w
                for s, sn, cs in ((0, s0, c0), (1, s1, c1), (2, s2, c2)):
                    if s > 0 and not stages:
                        break
                    R[s, i, 0, b] = R[s, i, 0, b] + a * sn
                    R[s, i, 1, b] = R[s, i, 1, b] + a * w * cs
                    R[s, i, 2, b] = R[s, i, 2, b] - a * w2 * sn
                    R[s, i, 3, b] = R[s, i, 3, b] - a * w2 * w * cs
                    R[s, i, 4, b] = R[s, i, 4, b] + a * w2 * w2 * sn
    if P.shared_ref:  # the same numbers for every point
        for s in range(3 if stages else 1):
            for i in range(n):
                for d in range(5):
                    for b in range(np.uint64(1), np.uint64(R.shape[3])):
                        R[s, i, d, b] = R[s, i, d, 0]


@jit_inline
def chain_batch_torques(
    t: float, t_step: float, hrow: int, P: ChainBatchParams, W: ChainBatchWork
) -> None:  # fmt: skip
    """W.d_link, W.d_motor: ``loops.chain.chain_measure``'s torques (the held ones of the step,
    or 0.0, then each torque term of ``uncertainty._term`` in row order)."""
    B = np.uint64(W.tau.shape[1])
    n = W.tau.shape[0]
    if P.held:  # the held random torques of the step (link, motor) per joint
        for i in range(n):
            for b in range(B):
                W.d_link[i, b] = W.H[hrow, 4 * n + 2 * i, b]
                W.d_motor[i, b] = W.H[hrow, 4 * n + 2 * i + 1, b]
    else:
        for i in range(n):
            for b in range(B):
                W.d_link[i, b] = 0.0
                W.d_motor[i, b] = 0.0
    for r in range(P.dist_kind.shape[0]):
        out = W.d_link[P.dist_joint[r]] if P.dist_ch[r] == 0 else W.d_motor[P.dist_joint[r]]
        if P.dist_kind[r] == STEP:
            for b in range(B):
                size = P.dist_abc[r, 1, b]
                out[b] += size if t_step >= P.dist_abc[r, 0, b] else 0.0
        else:  # a sin(w t + c) with trig.fsin
            term_sines(P.dist_abc[r], t, W.tmp[TRIG])
            for b in range(B):
                out[b] += P.dist_abc[r, 0, b] * W.tmp[TRIG, b]


@jit_inline
def chain_dynamics(
    Z: np.ndarray, L: np.ndarray, mu: np.ndarray, beta: np.ndarray, gravity: np.ndarray,
    tau: np.ndarray, d_link: np.ndarray, d_motor: np.ndarray, W: ChainBatchWork, dZ,
) -> None:  # fmt: skip
    """dZ[0:4n]: ``plants.chain.chain_rhs`` per point at the state Z[0:4n] with the links L
    (6, n, B) and their coefficients mu, beta, under the torques tau, d_link, d_motor (n, B);
    W.ph, W.dph and W.sn keep the absolute angles, rates and the angles' sines."""
    B = np.uint64(Z.shape[1])
    n = L.shape[1]
    M, h, ph, dph = W.M, W.h, W.ph, W.dph
    for b in range(B):  # absolute: phi = T q and phi' = T q', running sums from 0.0
        ph[0, b] = 0.0 + Z[0, b]
        dph[0, b] = 0.0 + Z[1, b]
    for i in range(1, n):
        for b in range(B):
            ph[i, b] = ph[i - 1, b] + Z[4 * i, b]
            dph[i, b] = dph[i - 1, b] + Z[4 * i + 1, b]
    for j in range(n):  # mass_and_bias; its sines and cosines, each a loop of its own
        for b in range(B):  # trig.fsin and fsincos: the series, then libm beyond LIMIT
            W.sn[j, b] = sincos_core(ph[j, b])[0]
        sin_fixup(ph[j], W.sn[j])
        for k in range(j + 1, n):
            for b in range(B):
                W.sd[j, k, b], W.cd[j, k, b] = sincos_core(ph[j, b] - ph[k, b])
            for b in range(B):
                d = ph[j, b] - ph[k, b]
                if not abs(d) <= LIMIT:
                    W.sd[j, k, b], W.cd[j, k, b] = np.sin(d), np.cos(d)
    for j in range(n):
        for b in range(B):
            M[j, j, b] = mu[j, j, b] + L[ch.INERTIA, j, b]
            h[j, b] = gravity[b] * beta[j, b] * W.sn[j, b]
    for j in range(n):
        for k in range(j + 1, n):
            for b in range(B):
                m, c, s = mu[j, k, b], W.cd[j, k, b], W.sd[j, k, b]
                M[j, k, b] = m * c
                M[k, j, b] = m * c
                h[j, b] += m * s * dph[k, b] * dph[k, b]
                h[k, b] -= m * s * dph[j, b] * dph[j, b]
    for j in range(n - 2, -1, -1):  # _suffix_sums
        for k in range(n):
            for b in range(B):
                M[j, k, b] += M[j + 1, k, b]
    for j in range(n):
        for k in range(n - 2, -1, -1):
            for b in range(B):
                M[j, k, b] += M[j, k + 1, b]
    for j in range(n - 2, -1, -1):
        for b in range(B):
            h[j, b] += h[j + 1, b]
    for i in range(n):
        for b in range(B):
            spring = L[ch.STIFFNESS, i, b] * (Z[4 * i, b] - Z[4 * i + 2, b])
            h[i, b] = d_link[i, b] - h[i, b] - spring
            dZ[4 * i, b] = Z[4 * i + 1, b]
            dZ[4 * i + 2, b] = Z[4 * i + 3, b]
            dZ[4 * i + 3, b] = (tau[i, b] + d_motor[i, b] + spring) / L[ch.MOTOR_INERTIA, i, b]
    # ldl_solve: each running sum of the scalar code kept in place (the same roundings)
    for j in range(n):
        for k in range(j):
            for b in range(B):
                M[j, j, b] -= M[j, k, b] * M[j, k, b] * M[k, k, b]
        for i in range(j + 1, n):
            for k in range(j):
                for b in range(B):
                    M[i, j, b] -= M[i, k, b] * M[j, k, b] * M[k, k, b]
            for b in range(B):
                M[i, j, b] = M[i, j, b] / M[j, j, b]
    for i in range(n):  # L y = b
        for k in range(i):
            for b in range(B):
                h[i, b] -= M[i, k, b] * h[k, b]
    for i in range(n - 1, -1, -1):  # D L' x = y
        for b in range(B):
            h[i, b] = h[i, b] / M[i, i, b]
        for k in range(i + 1, n):
            for b in range(B):
                h[i, b] -= M[k, i, b] * h[k, b]
    for i in range(n):
        for b in range(B):
            dZ[4 * i + 1, b] = h[i, b]


@jit_batch_part
def chain_dynamics_part(
    Z: np.ndarray, L: np.ndarray, mu: np.ndarray, beta: np.ndarray, gravity: np.ndarray,
    tau: np.ndarray, d_link: np.ndarray, d_motor: np.ndarray, W: ChainBatchWork, dZ,
) -> None:  # fmt: skip
    """``chain_dynamics`` compiled once, for the model-neural law's loop, which needs it twice
    per stage (the plant and the nominal model): inlined, the second copy added 4.6 s to that
    loop's compile. The other laws inline it: as a call, the PD's batch ran 1.4x slower
    (docs/speed.md)."""
    chain_dynamics(Z, L, mu, beta, gravity, tau, d_link, d_motor, W, dZ)


@jit_inline
def chain_batch_rhs(
    t: float, t_step: float, hrow: int, Z: np.ndarray, Rs: np.ndarray, P: ChainBatchParams,
    W: ChainBatchWork, dZ,
) -> None:  # fmt: skip
    """dZ = f(Z) at stage time t of the step that started at t_step, for every point
    (``loops.chain.chain_loop_rhs`` without a rate limit; the held signals of the step are row
    ``hrow`` of W.H); W.tau holds the applied torques."""
    B = np.uint64(Z.shape[1])
    n = P.links.shape[1]
    X = W.xm
    if P.held:  # chain_measure: xm = z + the noise held over the step
        for j in range(4 * n):
            for b in range(B):
                X[j, b] = Z[j, b] + W.H[hrow, j, b]
    else:
        for j in range(4 * n):
            for b in range(B):
                X[j, b] = Z[j, b]
    chain_batch_torques(t, t_step, hrow, P, W)
    T = W.tmp
    size = 3 * P.nb + 1
    if LAW == PD:  # (LAW: the law this loop was made for, a constant; ``batch_loops``)
        chain_batch_jets(Rs, P, W)
    elif LAW == MODEL_NEURAL:
        chain_batch_model_neural(X, Z, Rs, P, W, dZ)
    for i in range(n):
        if LAW == MODEL_NEURAL:
            for b in range(B):
                T[TAU, b] = W.jl[JL_TAU, i, b]
        elif LAW == NEURAL:  # controllers.chain.neural_chain_control
            for j in range(4):
                for b in range(B):
                    W.xj[j, b] = X[4 * i + j, b]
            batch_neural(W.xj, Z, 4 * n + i * size, Rs[i], P, W, dZ)
        elif LAW == PD:  # controllers.chain.pd_chain_law, joint i
            for b in range(B):
                k, J = P.links[ch.STIFFNESS, i, b], P.links[ch.MOTOR_INERTIA, i, b]
                q = Rs[i, 0, b]
                th = q + W.jets[3, i, 0, b] / k
                th1 = Rs[i, 1, b] + W.jets[3, i, 1, b] / k
                th2 = Rs[i, 2, b] + W.jets[3, i, 2, b] / k
                tau_ff = J * th2 - k * (q - th)
                T[TAU, b] = (
                    tau_ff + P.kp[b] * (th - X[4 * i + 2, b]) + P.kd[b] * (th1 - X[4 * i + 3, b])
                )
        else:
            for b in range(B):
                T[TAU, b] = 0.0
        for b in range(B):  # chain_loop_rhs: the saturated command, always clipped
            W.tau[i, b] = min(P.max_torque[i, b], max(-P.max_torque[i, b], T[TAU, b]))
    if P.term_kind.shape[0] > 0:
        chain_batch_links(t, t_step, P, W)
    if LAW == MODEL_NEURAL:
        chain_dynamics_part(Z, W.links, W.mu, W.beta, P.gravity, W.tau, W.d_link, W.d_motor, W, dZ)
    else:
        chain_dynamics(Z, W.links, W.mu, W.beta, P.gravity, W.tau, W.d_link, W.d_motor, W, dZ)


# rows of ChainBatchWork.jl: the model-neural law's values per joint
JL_N1, JL_N2, JL_PP, JL_G, JL_A, JL_IN1, JL_AHAT, JL_TAU, JL_G0, JL_G1, JL_G2 = range(11)
JL_DDPHI, JL_E2, JL_E4, JL_NORM = range(11, 15)
N_JL = 15


@jit_inline
def chain_batch_model_neural(
    X: np.ndarray, Z: np.ndarray, Rs: np.ndarray, P: ChainBatchParams, W: ChainBatchWork, dZ
) -> None:  # fmt: skip
    """W.jl[JL_TAU] and the controller's rates: ``controllers.chain.model_neural_chain_law``
    and ``model_neural_chain_control`` per point (the tracking law on the state's inputs;
    ``sim.batch`` batches no frozen weights): the nominal chain's link accelerations at the
    measured state, each joint's networks and residual filters, the model-neural steps
    (``controllers.model_neural_steps`` itself, called per point) and ``model_neural_rates``."""
    B = np.uint64(Z.shape[1])
    n, nb = P.links.shape[1], P.nb
    size = 2 * nb + 4
    jl, ph, dph, sn, cn = W.jl, W.ph, W.dph, W.sn, W.cn
    # the nominal model's rates at xm with no torque (chain_rhs with c.zero)
    chain_dynamics_part(X, P.links, P.mu, P.beta, P.gravity, W.zero, W.zero, W.zero, W, W.a0)
    for i in range(n):  # the first pass over the joints
        o = 4 * n + i * size
        phi = W.phin[i]
        for j in range(4):  # tanh(x / s), each a loop of its own
            for b in range(B):
                W.U[j, b] = np.tanh(X[4 * i + j, b] / P.mn_scales[j, b])
        batch_basis(W.U, P, phi)
        for b in range(B):
            jl[JL_PP, i, b] = 0.0
            jl[JL_G, i, b] = 0.0
            jl[JL_N1, i, b] = 0.0
            jl[JL_N2, i, b] = 0.0
        for j in range(nb):
            for b in range(B):
                jl[JL_PP, i, b] += phi[j, b] * phi[j, b]
        for j in range(i, n):
            for b in range(B):
                jl[JL_G, i, b] += P.mn_gb[j, b] * sn[j, b]
        for j in range(nb):  # common.dot_at
            for b in range(B):
                jl[JL_N1, i, b] += Z[o + j, b] * phi[j, b]
                jl[JL_N2, i, b] += Z[o + nb + j, b] * phi[j, b]
        for b in range(B):
            D0 = P.mn_D0[i, b]
            b0 = P.links[ch.STIFFNESS, i, b] / D0
            A = b0 * (X[4 * i + 2, b] - X[4 * i, b]) - jl[JL_G, i, b] / D0
            jl[JL_A, i, b] = A
            jl[JL_IN1, i, b] = jl[JL_N1, i, b] + (W.a0[4 * i + 1, b] - A)
            jl[JL_AHAT, i, b] = A + Z[o + 2 * nb, b]
    for j in range(n):  # the cosines of the absolute angles (their sines are W.sn)
        for b in range(B):
            cn[j, b] = sincos_core(ph[j, b])[1]
        cos_fixup(ph[j], cn[j])
    for i in range(n):  # the second pass: the law and the rates of joint i
        o = 4 * n + i * size
        f = o + 2 * nb
        for b in range(B):
            jl[JL_G0, i, b] = 0.0
            jl[JL_G1, i, b] = 0.0
            jl[JL_G2, i, b] = 0.0
            jl[JL_DDPHI, i, b] = 0.0
        for j in range(n):  # G_i / D0_i and its first two time derivatives
            for b in range(B):
                jl[JL_DDPHI, i, b] += jl[JL_AHAT, j, b]
            if j >= i:
                for b in range(B):
                    s, cs, gb, dp = sn[j, b], cn[j, b], P.mn_gb[j, b], dph[j, b]
                    jl[JL_G0, i, b] += gb * s
                    jl[JL_G1, i, b] += gb * cs * dp
                    jl[JL_G2, i, b] += gb * (cs * jl[JL_DDPHI, i, b] - s * dp * dp)
        for b in range(B):
            tf, D0 = P.tf[b], P.mn_D0[i, b]
            f1, df1, f2, J_hat = Z[f, b], Z[f + 1, b], Z[f + 2, b], Z[f + 3, b]
            ddf1 = (jl[JL_IN1, i, b] - f1 - 2.0 * tf * df1) / (tf * tf)
            df2 = (jl[JL_N2, i, b] - f2) / tf
            g0, g1, g2 = jl[JL_G0, i, b] / D0, jl[JL_G1, i, b] / D0, jl[JL_G2, i, b] / D0
            k0 = P.links[ch.STIFFNESS, i, b]
            b0 = k0 / D0
            x1, x2, x3, x4 = X[4 * i, b], X[4 * i + 1, b], X[4 * i + 2, b], X[4 * i + 3, b]
            r = (Rs[i, 0, b], Rs[i, 1, b], Rs[i, 2, b], Rs[i, 3, b], Rs[i, 4, b])
            gains = Gains(P.k1[b], P.k2[b], P.k3[b], P.k4[b])
            v, e2, _, e4, _, _, _, _, _ = model_neural_steps(
                x1, x2, x3, x4, r, gains, b0, jl[JL_AHAT, i, b], g0, g1, g2, f1, df1, ddf1, f2
            )
            J_used = J_hat if P.adapt_J[b] != 0.0 else P.links[ch.MOTOR_INERTIA, i, b]
            jl[JL_TAU, i, b] = J_used * v - k0 * (x1 - x3)
            jl[JL_E2, i, b], jl[JL_E4, i, b] = e2, e4
            jl[JL_NORM, i, b] = 1.0 / (1.0 + jl[JL_PP, i, b])  # model_neural_rates
            dZ[f, b] = Z[f + 1, b]
            dZ[f + 1, b] = ddf1
            dZ[f + 2, b] = df2
            rate = -P.J_gain[b] * e4 * v  # inertia_rate, its projection a select
            pinned = ((J_hat <= P.J_min[b]) & (rate < 0.0)) | ((J_hat >= P.J_max[b]) & (rate > 0.0))
            dZ[f + 3, b] = 0.0 if pinned | (P.adapt_J[b] == 0.0) else rate
        for j in range(nb):  # dW/dt = Gamma (phi e / (1 + phi'phi) - sigma W)
            for b in range(B):
                phi_j, norm, sigma = W.phin[i, j, b], jl[JL_NORM, i, b], P.sigma[b]
                dZ[o + j, b] = P.gamma1[b] * (phi_j * jl[JL_E2, i, b] * norm - sigma * Z[o + j, b])
                dZ[o + nb + j, b] = P.gamma2[b] * (
                    phi_j * jl[JL_E4, i, b] * norm - sigma * Z[o + nb + j, b]
                )


@jit_inline
def chain_batch_links(t: float, t_step: float, P: ChainBatchParams, W: ChainBatchWork) -> None:
    """W.links: ``loops.chain.chain_params_at`` per point (nominal times 1 + the sum of the
    link's terms), then W.mu, W.beta: ``plants.chain.coefficients`` of them."""
    B = np.uint64(W.links.shape[2])
    L, n = W.links, W.links.shape[1]
    for p in range(6):
        for i in range(n):
            for b in range(B):
                L[p, i, b] = 1.0
    for r in range(P.term_kind.shape[0]):
        out = L[P.term_which[r], P.term_link[r]]
        batch_term(P.term_kind[r], P.term_abc[r], t, t_step, out, W.tmp[TRIG])
    for p in range(6):
        for i in range(n):
            for b in range(B):
                L[p, i, b] *= P.links[p, i, b]
    mu, beta = W.mu, W.beta
    for j in range(n):
        for k in range(j, n):
            for b in range(B):
                outer = 0.0  # mass of the links beyond k, each seen at l_j l_k
                for i in range(k + 1, n):
                    outer += L[ch.MASS, i, b]
                a_kj = L[ch.COM, k, b] if j == k else L[ch.LENGTH, j, b]
                v = L[ch.MASS, k, b] * a_kj * L[ch.COM, k, b] + (
                    L[ch.LENGTH, j, b] * L[ch.LENGTH, k, b] * outer
                )
                mu[j, k, b] = v
                mu[k, j, b] = v
        for b in range(B):
            outer = 0.0
            for i in range(j + 1, n):
                outer += L[ch.MASS, i, b]
            beta[j, b] = L[ch.MASS, j, b] * L[ch.COM, j, b] + L[ch.LENGTH, j, b] * outer


@jit_inline
def _lane_jets(Rs: np.ndarray, P: ChainBatchParams, J: np.ndarray, b) -> None:
    """J[:, :, :, b]: ``controllers.chain.inverse_dynamics_jets`` of lane b, the same
    operations in the same order (a lane at a time: the jets are a few sincos per joint
    pair, and shared by every lane in a gain sweep)."""
    n = J.shape[1]
    for d in range(3):
        s0 = s1 = s2 = 0.0
        for i in range(n):
            s0 += Rs[i, d, b]
            s1 += Rs[i, d + 1, b]
            s2 += Rs[i, d + 2, b]
            J[d, i, 0, b], J[d, i, 1, b], J[d, i, 2, b] = s0, s1, s2
    acc0 = acc1 = acc2 = 0.0
    for j in range(n - 1, -1, -1):
        sj = jet_sincos(J[0, j, 0, b], J[0, j, 1, b], J[0, j, 2, b])
        g = P.gravity[b] * P.beta[j, b]
        inertia = P.links[ch.INERTIA, j, b]
        t0 = g * sj[0] + inertia * J[2, j, 0, b]
        t1 = g * sj[1] + inertia * J[2, j, 1, b]
        t2 = g * sj[2] + inertia * J[2, j, 2, b]
        for k in range(n):
            sc = jet_sincos(
                J[0, j, 0, b] - J[0, k, 0, b], J[0, j, 1, b] - J[0, k, 1, b],
                J[0, j, 2, b] - J[0, k, 2, b],
            )  # fmt: skip
            ca = jet_mul(sc[3], sc[4], sc[5], J[2, k, 0, b], J[2, k, 1, b], J[2, k, 2, b])
            v0, v1, v2 = J[1, k, 0, b], J[1, k, 1, b], J[1, k, 2, b]
            vv = jet_mul(v0, v1, v2, v0, v1, v2)
            sv = jet_mul(sc[0], sc[1], sc[2], vv[0], vv[1], vv[2])
            m = P.mu[j, k, b]
            t0 += m * (ca[0] + sv[0])
            t1 += m * (ca[1] + sv[1])
            t2 += m * (ca[2] + sv[2])
        acc0 += t0
        acc1 += t1
        acc2 += t2
        J[3, j, 0, b], J[3, j, 1, b], J[3, j, 2, b] = acc0, acc1, acc2


@jit_inline
def chain_batch_jets(Rs: np.ndarray, P: ChainBatchParams, W: ChainBatchWork) -> None:
    """W.jets: the PD's jets of the nominal inverse dynamics along each point's reference
    (for point 0 alone, copied, when every point has the same references and links)."""
    B = np.uint64(W.jets.shape[3])
    B1 = np.uint64(1) if P.pd_shared else B
    for b in range(B1):
        _lane_jets(Rs, P, W.jets, b)
    if P.pd_shared:
        n = W.jets.shape[1]
        for i in range(n):
            for d in range(3):
                for b in range(B1, B):
                    W.jets[3, i, d, b] = W.jets[3, i, d, 0]


@jit_inline
def chain_batch_observe(
    t: float, k: int, Z: np.ndarray, Rs: np.ndarray, P: ChainBatchParams, W: ChainBatchWork
) -> int:  # fmt: skip
    """``loops.chain.chain_stage``'s metrics per joint (e1 = z[4i] - r_i and the applied
    torque), then ``metrics.error_beyond`` over the joints; returns how many lanes stopped."""
    B = np.uint64(Z.shape[1])
    n = P.links.shape[1]
    for i in range(n):
        for b in range(B):
            W.tmp[E1, b] = Z[4 * i, b] - Rs[i, 0, b]
        batch_accumulate(t, k == 0, P.ss_from, W.acc[i], W.tmp[E1], W.tau[i])
    stopped = 0
    for b in range(B):
        if W.active[b] == 0:
            continue
        beyond = False
        for i in range(n):
            beyond |= not W.acc[i, mt.MAX_E, b] <= P.error_bound[b]
        if beyond:
            stop_lane(b, ERROR_BOUND, k, Z, W)
            stopped += 1
    return stopped


# the chain's, by law (``ChainBatchParams.law``)
chain_batch_runs = batch_loops(
    "chain", chain_batch_references, chain_batch_rhs, chain_batch_observe,
    (NEURAL, PD, MODEL_NEURAL, NONE),
)  # fmt: skip


def new_chain_work(n: int, nz: int, nb: int, P: ChainBatchParams, held_rows: int = 0):
    """The work arrays of a batch of n links and nz states with the parameters P (the links in
    effect start as P's, for runs without time-varying terms); ``held_rows``: the rows of
    W.H (0 without held signals)."""
    B = P.links.shape[-1]
    acc = np.zeros((n, mt.N_ACC, B))
    acc[:, mt.MAX_SS] = -1.0

    def z(*shape: int) -> np.ndarray:
        return np.zeros((*shape, B))

    return ChainBatchWork(
        z(nz), z(nz), z(nz), z(nz), z(3, n, 5), z(nb), z(N_TMP), np.ones(B, dtype=np.int64),
        np.full(B, OK, dtype=np.int64), np.zeros(B, dtype=np.int64), acc, np.zeros(B), z(nz),
        z(4 * n), z(4), z(n), z(n), z(n), z(n, n), z(n), z(n), z(n), z(n), z(n, n), z(n, n),
        P.links.copy(), P.mu.copy(), P.beta.copy(), z(4, n, 3), z(held_rows, 6 * n), z(4 * n),
        z(4), z(n, nb), z(N_JL, n), z(n), z(n),
    )  # fmt: skip
