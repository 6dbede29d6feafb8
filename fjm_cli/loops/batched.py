"""Many sweep points in one loop: the paper's controller, model-neural, the PD, the exact-model
limit or no control on the single link, vectorised across points.

A batch holds B experiments that share their structure (the single link, the ``neural``
controller with the same network kind and basis size, the ``model-neural`` with the same
network, law, inputs and observer (not frozen), or the ``pd``, ``exact`` or ``none``, the same
dt and number of steps, the same number of reference terms, the same kinds of time-varying
parameters and disturbance torques, with or without a torque limit and per-step random signals,
and no other ``uncertainty:``); every parameter may differ, and each point draws its own random
signals (``sim.batch.run_batch``). The state is Z[i, b] (state i of point b), with the points as
the innermost, contiguous axis, and every operation of ``loops.rk4._run_steps`` is written as a
loop over b in the same order of floating-point operations as the scalar loop, so that each
point's result equals its scalar run to the last bit (``tests/test_batch.py``) and the compiler
can vectorise across points. Transcendentals (the plant's sine, the RBF's exponential) have
their own loops: without a vector math library they are scalar calls, which would keep the rest
of a loop scalar too.

The lane index b is unsigned (``np.uint64``): numba then adds no negative-index wraparound to
Z[i, b], which LLVM could not always remove and which made it gather lanes instead of loading
them, or not vectorise at all. The right-hand side's loops over b hold no branch on the point
and no array load that only one side of a condition makes (both values are computed, then
selected): LLVM keeps such a loop scalar. (The divergence checks after each step do branch.)
Compiled with ``_jit.jit_batch`` (LLVM told that the arrays do not overlap, without which it
does not vectorise these loops). A point that diverges is done: its status, step count and
state (the offending one) are kept; its lane goes on computing, unread, so that no loop needs a
branch per point, and its batch-mates go on. The batch stops when every point has diverged.
"""

from __future__ import annotations

import types
from typing import Any, NamedTuple

import numpy as np

from fjm_cli.controllers.backstepping import Gains
from fjm_cli.controllers.exact import ExactCtl, exact_law
from fjm_cli.core import metrics as mt
from fjm_cli.core.approximators import CHEBYSHEV, N_INPUTS
from fjm_cli.core.integrator import N_STAGES, RK4_A, RK4_B, RK4_C
from fjm_cli.core.jit import BATCH_LOOP_NAME, jit_batch, jit_inline
from fjm_cli.core.trig import LIMIT, cos_fixup, sin_fixup, sincos_core
from fjm_cli.loops.rk4 import DIVERGED, ERROR_BOUND, OK
from fjm_cli.plants.single_link import PlantParams
from fjm_cli.plants.uncertainty import DRIFT, STEP


class BatchParams(NamedTuple):
    """Per-point parameters, each (B,) unless said otherwise."""

    D: np.ndarray
    J: np.ndarray
    m: np.ndarray
    l: np.ndarray
    g: np.ndarray
    k: np.ndarray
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
    amp: np.ndarray  # (T, B) reference sine terms
    freq: np.ndarray  # (T, B)
    phase: np.ndarray  # (T, B)
    offset: np.ndarray
    rot_s: np.ndarray  # (T, B) sin(w dt / 2)
    rot_c: np.ndarray  # (T, B) cos(w dt / 2)
    ss_from: np.ndarray
    bound: np.ndarray
    error_bound: np.ndarray  # (B,) [rad] bound of |e1| (inf: none)
    shared_ref: bool  # every point has the same reference: evaluated once, for point 0
    net_kind: int
    order: int
    nb: int
    centers: np.ndarray  # (nb, 4, B) RBF centres; (0, 4, B) for Chebyshev
    width: np.ndarray  # (B,) RBF width
    term_which: np.ndarray  # (n,) int64: the parameter of each uncertainty.param_terms row
    term_kind: np.ndarray  # (n,) int64: DRIFT, STEP or RAMP
    term_abc: np.ndarray  # (n, 3, B) its a, b, c per point
    dist_ch: np.ndarray  # (m,) int64: the channel of each torque_terms row (0 link, 1 motor)
    dist_kind: np.ndarray  # (m,) int64: SINE or STEP
    dist_abc: np.ndarray  # (m, 3, B) its a, b, c per point [N m]
    saturated: bool  # every point has a torque limit (uncertainty.actuator.max_torque)
    max_torque: np.ndarray  # (B,) [N m]
    law: int  # NEURAL (controllers.neural, the paper's) or PD (controllers.pd)
    held: bool  # every point draws per-step random signals (noise, random torques): W.H
    kp: np.ndarray  # (B,) PD: [N m/rad] (unread by NEURAL)
    kd: np.ndarray  # (B,) PD: [N m s/rad]
    mn: np.ndarray  # (N_MN, B) MODEL_NEURAL's constants (rows MN_B0..MN_RATIO; zeros else)
    mn_pe: bool  # MODEL_NEURAL: the prediction-error law (else tracking)
    mn_ref: bool  # MODEL_NEURAL: reference inputs (else the state's)
    mn_obs: bool  # MODEL_NEURAL: the disturbance observer
    n_coulomb: int  # MODEL_NEURAL with reference inputs: the Coulomb-like terms
    mn_ref_shared: bool  # ... and shared_ref with the same s0, s1, v0, ratio: tanh once, point 0


class BatchWork(NamedTuple):
    """Scratch of the batched loop (nothing under it allocates)."""

    K0: np.ndarray  # (nz, B)
    Ks: np.ndarray
    zn: np.ndarray
    zs: np.ndarray
    R: np.ndarray  # (3, 5, B) the reference at t, t + dt/2, t + dt
    phi: np.ndarray  # (nb, B)
    tmp: np.ndarray  # (N_TMP, B) per-point intermediates
    active: np.ndarray  # (B,) 1 while the point is advanced
    status: np.ndarray  # (B,) int64
    steps: np.ndarray  # (B,) int64: completed steps
    acc: np.ndarray  # (N_ACC, B) the metrics accumulators
    bad: np.ndarray  # (B,) scratch: components beyond the bound at this step
    kept: np.ndarray  # (nz, B) the state each diverged point diverged with
    xm: np.ndarray  # (4, B) the measured state (with P.held: the state plus the noise)
    H: np.ndarray  # (rows, 6, B) the held signals of steps k_start.. (``HeldStream`` columns)
    U: np.ndarray  # (4, B) MODEL_NEURAL: the networks' inputs tanh(x_i / s_i)
    G: np.ndarray  # (nb, B) MODEL_NEURAL's prediction-error law: P phif
    ROW: np.ndarray  # (nb, B) and a row of P^2


# rows of BatchWork.tmp (R_D..R_K: the relative factors of the time-varying parameters;
# D_L, D_M: the disturbance torques on the link and the motor;
# SQ, CQ: sin and cos of the PD's reference q_ld)
E1H, D2H, E2H, TAU, E1, E2, E3, E4, LEAK, SIN, R_D, R_J, R_M, R_L, R_K, D_L, D_M, SQ, CQ = range(19)
LAW_E1, NUM = 19, 20  # the law's e1 and the numerator of its tau (26)
V, NORM = 21, 22  # MODEL_NEURAL: the motor acceleration asked for, 1 / (1 + phi'phi)
# and: the filters' inputs, the nominal accelerations A and B, J_used, the motor network in
# motor-acceleration units, the targets y1, y2, m^2, eps, a Coulomb term's velocity scale
IN1, IN2, A_NOM, B_NOM, J_USED, N2A, Y1, Y2, M2, EPS, VC = range(23, 34)
TRIG = 34  # scratch: the sines of a drift or disturbance term, before their fix-ups
N_TMP = 35
# BatchParams.law (and ChainBatchParams.law): controllers.neural (the paper's), pd,
# model_neural, none (tau = 0), exact (backstepping with the true model)
NEURAL, PD, MODEL_NEURAL, NONE, EXACT = range(5)
LAW_NAMES = {NEURAL: "neural", PD: "pd", MODEL_NEURAL: "model-neural", NONE: "none",
             EXACT: "exact"}  # fmt: skip
# The law of a batched loop: each law has a loop of its own (``batch_loops``), which reads LAW
# as a constant, so that numba types and compiles only its own law (the paper CNN's loop then
# compiles in 4.4-4.9 s, against 11.0-12.9 s for all five laws in one; docs/speed.md "A
# batched loop per law"). This module's value is only the default of functions not made for
# one law.
LAW = NEURAL
# rows of BatchParams.mn: ``controllers.model_neural.ModelNeuralCtl``'s b0, c0, k0, J0, sigma,
# tf, adapt_J (1.0 or 0.0), J_gain, J_min, J_max, its 4 input scales, lam, beta, p0, lo, v0
# and ratio
MN_B0, MN_C0, MN_K0, MN_J0, MN_SIGMA, MN_TF, MN_ADAPT, MN_JG, MN_JMIN, MN_JMAX, MN_S0 = range(11)
MN_LAM, MN_BETA, MN_P0, MN_LO, MN_V0, MN_RATIO = range(MN_S0 + 4, MN_S0 + 10)
N_MN = MN_RATIO + 1


@jit_inline
def batch_references(t: float, P: BatchParams, R: np.ndarray, stages: bool) -> None:
    """R[s, d, b]: ``reference.reference_stages`` per point (``stages``), else only R[0] as
    ``reference.reference_derivatives`` (the same first stage)."""
    B = np.uint64(1 if P.shared_ref else R.shape[2])
    for s in range(3):
        for b in range(B):
            R[s, 0, b] = P.offset[b]
            for d in range(1, 5):
                R[s, d, b] = 0.0
    for i in range(P.amp.shape[0]):
        for b in range(B):
            a, w, ph = P.amp[i, b], P.freq[i, b], P.phase[i, b]
            s0, c0 = np.sin(w * t + ph), np.cos(w * t + ph)
            sr, cr = P.rot_s[i, b], P.rot_c[i, b]
            s1, c1 = s0 * cr + c0 * sr, c0 * cr - s0 * sr
            s2, c2 = s1 * cr + c1 * sr, c1 * cr - s1 * sr
            w2 = w * w
            for s, sn, cs in ((0, s0, c0), (1, s1, c1), (2, s2, c2)):
                if s > 0 and not stages:
                    break
                R[s, 0, b] = R[s, 0, b] + a * sn
                R[s, 1, b] = R[s, 1, b] + a * w * cs
                R[s, 2, b] = R[s, 2, b] - a * w2 * sn
                R[s, 3, b] = R[s, 3, b] - a * w2 * w * cs
                R[s, 4, b] = R[s, 4, b] + a * w2 * w2 * sn
    if P.shared_ref:  # the same numbers for every point
        for s in range(3 if stages else 1):
            for d in range(5):
                for b in range(np.uint64(1), np.uint64(R.shape[2])):
                    R[s, d, b] = R[s, d, 0]


@jit_inline
def batch_rhs(
    t: float, t_step: float, hrow: int, Z: np.ndarray, Rs: np.ndarray, P: BatchParams,
    W: BatchWork, dZ,
):  # fmt: skip
    """dZ = f(Z) at stage time t of the step that started at t_step, for every point
    (``loops.single_link.closed_loop_rhs`` with ``controllers.neural_control`` or
    ``controllers.pd.pd_control`` and ``plant.plant_rhs``; the plant's parameters vary as
    ``uncertainty.plant_at``, deterministic torques act as ``uncertainty.torques_at``, the
    actuator saturates; the held signals of the step are row ``hrow`` of W.H);
    W.tmp[TAU] holds each point's applied torque."""
    B = np.uint64(Z.shape[1])
    T = W.tmp
    X = W.xm  # always its own array: a pointer that may be Z or W.xm kept loops scalar
    if P.held:  # loops.single_link.measure: xm = z + the noise held over the step
        for i in range(4):
            for b in range(B):
                X[i, b] = Z[i, b] + W.H[hrow, i, b]
    else:
        for i in range(4):
            for b in range(B):
                X[i, b] = Z[i, b]
    if LAW == PD:  # (LAW: the law this loop was made for, a constant; ``batch_loops``)
        batch_pd(X, Rs, P, T)
    elif LAW == EXACT:
        batch_exact(X, Rs, P, T)
    elif LAW == NONE:
        for b in range(B):
            T[TAU, b] = 0.0
    elif LAW == MODEL_NEURAL:
        batch_model_neural(X, Z, Rs, P, W, dZ)
    else:
        batch_neural(X, Z, 4, Rs, P, W, dZ)
    if P.saturated:  # loops.single_link.closed_loop_rhs: the actuator's limit, after the law
        for b in range(B):
            T[TAU, b] = min(P.max_torque[b], max(-P.max_torque[b], T[TAU, b]))
    batch_plant(t, t_step, hrow, Z, P, W, dZ)


@jit_inline
def batch_pd(X: np.ndarray, Rs: np.ndarray, P: BatchParams, T: np.ndarray) -> None:
    """T[TAU]: ``controllers.pd.pd_law`` per point from the measured state X, on its nominal
    plant (the PD's model is the experiment's plant section, as ``simulation.pd_part``
    builds it)."""
    B = np.uint64(X.shape[1])
    B1 = np.uint64(1) if P.shared_ref else B  # the same q_ld everywhere: one sin and cos for all
    for b in range(B1):
        T[SQ, b] = np.sin(Rs[0, b])
        T[CQ, b] = np.cos(Rs[0, b])
    for b in range(B1, B):
        T[SQ, b] = T[SQ, 0]
        T[CQ, b] = T[CQ, 0]
    for b in range(B):
        D, mgl, k = P.D[b], P.m[b] * P.g[b] * P.l[b], P.k[b]
        q, q1, q2, q3, q4 = Rs[0, b], Rs[1, b], Rs[2, b], Rs[3, b], Rs[4, b]
        sq, cq = T[SQ, b], T[CQ, b]
        th = q + (D * q2 + mgl * sq) / k
        th1 = q1 + (D * q3 + mgl * cq * q1) / k
        th2 = q2 + (D * q4 + mgl * (cq * q2 - sq * q1 * q1)) / k
        tau_ff = P.J[b] * th2 - k * (q - th)
        T[TAU, b] = tau_ff + P.kp[b] * (th - X[2, b]) + P.kd[b] * (th1 - X[3, b])


@jit_inline
def batch_exact(X: np.ndarray, Rs: np.ndarray, P: BatchParams, T: np.ndarray) -> None:
    """T[TAU]: ``controllers.exact.exact_law`` itself per point, from the measured state X,
    with its plant section's model (the nominal plant, as ``simulation.exact_part`` builds
    it): the same function, so the same bits."""
    for b in range(np.uint64(X.shape[1])):
        c = ExactCtl(
            Gains(P.k1[b], P.k2[b], P.k3[b], P.k4[b]),
            PlantParams(P.D[b], P.J[b], P.m[b], P.l[b], P.g[b], P.k[b]),
        )
        xm = (X[0, b], X[1, b], X[2, b], X[3, b])
        r = (Rs[0, b], Rs[1, b], Rs[2, b], Rs[3, b], Rs[4, b])
        T[TAU, b] = exact_law(c, xm, r)[0]


@jit_inline
def batch_chebyshev(X: np.ndarray, n_in: int, order: int, phi: np.ndarray) -> None:
    """phi[:, b] = (1, T1..Tn(x_0), ..., T1..Tn(x_{n_in - 1})) of X[:, b], eq. (3)-(4), in the
    order of operations of ``approximators.chebyshev_basis``."""
    B = np.uint64(X.shape[1])
    for b in range(B):
        phi[0, b] = 1.0
    for j in range(n_in):
        base = 1 + j * order
        for b in range(B):
            phi[base, b] = X[j, b]
        if order > 1:
            for b in range(B):
                phi[base + 1, b] = 2.0 * X[j, b] * phi[base, b] - 1.0
        for i in range(2, order):
            for b in range(B):
                phi[base + i, b] = 2.0 * X[j, b] * phi[base + i - 1, b] - phi[base + i - 2, b]


@jit_inline
def batch_basis(X: np.ndarray, P: BatchParams, phi: np.ndarray) -> None:
    """phi[:, b] = ``approximators.basis`` of the inputs X[0:4, b], every point."""
    B = np.uint64(X.shape[1])
    nb = P.nb
    if P.net_kind == CHEBYSHEV:  # approximators.chebyshev_basis
        batch_chebyshev(X, N_INPUTS, P.order, phi)
    else:  # approximators.rbf_basis
        for n in range(nb):
            for b in range(B):
                r2 = 0.0
                for j in range(N_INPUTS):
                    d = X[j, b] - P.centers[n, j, b]
                    r2 += d * d
                phi[n, b] = np.exp(-r2 / (2.0 * P.width[b] * P.width[b]))


@jit_inline
def batch_neural(
    X: np.ndarray, Z: np.ndarray, zo: int, Rs: np.ndarray, P, W, dZ
) -> None:  # fmt: skip
    """T[TAU] and the network's rates dZ[zo:]: ``controllers.neural_joint`` per point, from
    the measured state X (4, B) of the joint and the network's own states from Z[zo]."""
    B = np.uint64(Z.shape[1])
    nb = P.nb
    o1, o2, o3, oa = zo, zo + nb, zo + 2 * nb, zo + 3 * nb
    phi, T = W.phi, W.tmp
    batch_basis(X, P, phi)
    for b in range(B):
        T[E1H, b] = 0.0
        T[D2H, b] = 0.0
        T[E2H, b] = 0.0
    for j in range(nb):  # controllers._dot, eq. (31)
        for b in range(B):
            T[E1H, b] += Z[o1 + j, b] * phi[j, b]
            T[D2H, b] += Z[o2 + j, b] * phi[j, b]
            T[E2H, b] += Z[o3 + j, b] * phi[j, b]
    for b in range(B):  # controller.backstepping, eq. (6)-(26), and alpha_rate (39)
        x1, x2, x3, x4 = X[0, b], X[1, b], X[2, b], X[3, b]
        r0, r1, r2, r3, r4 = Rs[0, b], Rs[1, b], Rs[2, b], Rs[3, b], Rs[4, b]
        k1, k2, k3, k4 = P.k1[b], P.k2[b], P.k3[b], P.k4[b]
        e1 = x1 - r0
        x2d = r1 - k1 * e1
        e2 = x2 - x2d
        x2d_dot = r2 - k1 * (x2 - r1)
        x3d = -T[E1H, b] + x2d_dot - k2 * e2 - e1
        e3 = x3 - x3d
        Delta1 = r3 - k1 * (x3 - r2) - k2 * (x3 - x2d_dot) - x2 + r1
        x4d = Delta1 - T[D2H, b] - k3 * e3 - e2
        e4 = x4 - x4d
        eps1 = (
            r4
            - k1 * (x4 - r3)
            - k2 * (x4 - r3 + k1 * (x3 - r2))
            - x3
            + r2
            - k3 * (x4 - Delta1)
            - (x3 - x2d_dot)
        )
        T[NUM, b] = -T[E2H, b] + eps1 - k4 * e4 - e3
        T[LAW_E1, b], T[E2, b], T[E3, b], T[E4, b] = e1, e2, e3, e4
    for b in range(B):  # eq. (26) and alpha_rate (39); a loop of its own, so that both vectorise
        e1, e2, e3, e4 = T[LAW_E1, b], T[E2, b], T[E3, b], T[E4, b]
        alpha_hat = Z[oa, b]
        tau = T[NUM, b] / alpha_hat
        s = e4 * tau
        # backstepping.alpha_rate without its branch (LLVM keeps a loop with a branch per point
        # scalar): both values first, then a select; the same numbers
        grow = (s > 0.0) | (alpha_hat > P.alpha_min[b])
        rate, floor = s / P.eta[b], P.floor_rate[b]
        dZ[oa, b] = rate if grow else floor
        T[LEAK, b] = P.leakage[b] * np.sqrt(e1 * e1 + e2 * e2 + e3 * e3 + e4 * e4)
        T[TAU, b] = tau
    for j in range(nb):  # controller.weight_rate, eq. (33)
        for b in range(B):
            leak = T[LEAK, b]
            dZ[o1 + j, b] = P.gamma1[b] * (phi[j, b] * T[E2, b] - leak * Z[o1 + j, b])
            dZ[o2 + j, b] = P.gamma2[b] * (phi[j, b] * T[E3, b] - leak * Z[o2 + j, b])
            dZ[o3 + j, b] = P.gamma3[b] * (phi[j, b] * T[E4, b] - leak * Z[o3 + j, b])


@jit_inline
def batch_reference_basis(Rs: np.ndarray, P: BatchParams, W: BatchWork) -> None:
    """phi[:, b] = ``approximators.reference_basis`` of each point's reference Rs[:, b]."""
    B = np.uint64(Rs.shape[1])
    B1 = np.uint64(1) if P.mn_ref_shared else B  # the same arguments everywhere: one tanh each
    phi, U, T, M = W.phi, W.U, W.tmp, P.mn
    for i in range(2):  # u0, u1: the scalar calls of tanh, each a loop of its own
        for b in range(B1):
            U[i, b] = np.tanh(Rs[i, b] / M[MN_S0 + i, b])
        for b in range(B1, B):
            U[i, b] = U[i, 0]
    if P.net_kind == CHEBYSHEV:
        batch_chebyshev(U, 2, P.order, phi)
        o = 1 + 2 * P.order
    else:
        o = P.centers.shape[0]
        for n in range(o):
            for b in range(B):
                d0, d1 = U[0, b] - P.centers[n, 0, b], U[1, b] - P.centers[n, 1, b]
                phi[n, b] = np.exp(-(d0 * d0 + d1 * d1) / (2.0 * P.width[b] * P.width[b]))
    for b in range(B):
        T[VC, b] = M[MN_V0, b]
    for j in range(P.n_coulomb):
        for b in range(B1):
            phi[o + j, b] = np.tanh(Rs[1, b] / T[VC, b])
        for b in range(B1, B):
            phi[o + j, b] = phi[o + j, 0]
        for b in range(B):
            T[VC, b] *= M[MN_RATIO, b]


@jit_inline
def batch_model_neural(
    X: np.ndarray, Z: np.ndarray, Rs: np.ndarray, P: BatchParams, W: BatchWork, dZ
) -> None:  # fmt: skip
    """T[TAU] and the controller's rates dZ[4:]: ``controllers.model_neural.model_neural_control``
    per point: the networks on tanh(x_i / s_i) or on the reference, the filtered residuals
    (with the observer's estimates), the nominal-model steps, ``model_neural_rates`` and
    ``inertia_rate`` (its projection a select), then ``prediction_error_rates`` and
    ``observer_rates`` (``sim.batch`` batches no frozen weights)."""
    B = np.uint64(Z.shape[1])
    nb = P.nb
    o1, o2, of = 4, 4 + nb, 4 + 2 * nb  # W1, W2, then f1, df1, f2, J_hat
    o_pe = of + 4  # the prediction-error law's states, then the observer's
    o_dob = o_pe + (4 + nb + 2 * nb * nb if P.mn_pe else 0)
    phi, T, U, M = W.phi, W.tmp, W.U, P.mn
    if P.mn_ref:
        batch_reference_basis(Rs, P, W)
    else:
        for i in range(N_INPUTS):  # the scalar calls of tanh, each a loop of its own
            for b in range(B):
                U[i, b] = np.tanh(X[i, b] / M[MN_S0 + i, b])
        batch_basis(U, P, phi)
    for b in range(B):
        T[E1H, b] = 0.0
        T[D2H, b] = 0.0
        T[E2H, b] = 0.0
    for j in range(nb):  # common.dot_at for n1 and n2, and phi'phi
        for b in range(B):
            T[E1H, b] += Z[o1 + j, b] * phi[j, b]
            T[D2H, b] += Z[o2 + j, b] * phi[j, b]
            T[E2H, b] += phi[j, b] * phi[j, b]
    for b in range(B):  # trig.fsincos: the series for every point, then libm beyond LIMIT
        T[SQ, b], T[CQ, b] = sincos_core(X[0, b])
    sin_fixup(X[0], T[SQ])
    cos_fixup(X[0], T[CQ])
    if P.mn_pe:  # the filters' inputs: n1, and n2 (tracking) or b0 n2 (prediction error)
        for b in range(B):
            T[IN1, b], T[IN2, b] = T[E1H, b], M[MN_B0, b] * T[D2H, b]
            T[N2A, b] = T[D2H, b]
    else:
        for b in range(B):
            T[IN1, b], T[IN2, b] = T[E1H, b], T[D2H, b]
            T[N2A, b] = T[D2H, b] / M[MN_B0, b]
    if P.mn_obs:  # plus the observer's estimates of the networks' remainders
        for b in range(B):
            lo = M[MN_LO, b]
            dob1 = lo * (X[1, b] - Z[o_dob, b]) - Z[o_dob + 1, b]
            dob2 = lo * (X[3, b] - Z[o_dob + 2, b]) - Z[o_dob + 3, b]
            T[IN1, b] += dob1
            T[IN2, b] += M[MN_B0, b] * dob2
    for b in range(B):  # model_neural_law and model_neural_steps
        b0, c0, tf = M[MN_B0, b], M[MN_C0, b], M[MN_TF, b]
        k1, k2, k3, k4 = P.k1[b], P.k2[b], P.k3[b], P.k4[b]
        r0, r1, r2, r3, r4 = Rs[0, b], Rs[1, b], Rs[2, b], Rs[3, b], Rs[4, b]
        in1, in2 = T[IN1, b], T[IN2, b]
        f1, df1, f2, J_hat = Z[of, b], Z[of + 1, b], Z[of + 2, b], Z[of + 3, b]
        x1, x2, x3, x4 = X[0, b], X[1, b], X[2, b], X[3, b]
        s1, c1 = T[SQ, b], T[CQ, b]
        T[A_NOM, b] = b0 * (x3 - x1) - c0 * s1
        ddf1 = (in1 - f1 - 2.0 * tf * df1) / (tf * tf)
        df2 = (in2 - f2) / tf
        g0 = c0 * s1
        a_hat = b0 * (x3 - x1) - g0 + f1
        g1 = c0 * c1 * x2
        g2 = c0 * (c1 * a_hat - s1 * x2 * x2)
        e1 = x1 - r0
        x2d = r1 - k1 * e1
        e2 = x2 - x2d
        x2d_dot = r2 - k1 * (x2 - r1)
        X3d = b0 * r0 + g0 - f1 + x2d_dot - k2 * e2 - e1
        e3 = b0 * x3 - X3d
        dx2d_dot = r3 - k1 * (a_hat - r2)
        de1 = x2 - r1
        de2 = a_hat - x2d_dot
        dX3d = b0 * r1 + g1 - df1 + dx2d_dot - k2 * de2 - de1
        X4d = dX3d - k3 * e3 - e2
        e4 = b0 * x4 - X4d
        da_hat = b0 * (x4 - x2) - g1 + df1
        ddx2d_dot = r4 - k1 * (da_hat - r3)
        dde2 = da_hat - dx2d_dot
        dde1 = a_hat - r2
        d_dX3d = b0 * r2 + g2 - ddf1 + ddx2d_dot - k2 * dde2 - dde1
        de3 = b0 * x4 - dX3d
        dX4d = d_dX3d - k3 * de3 - de2
        v = (dX4d - k4 * e4 - e3 - f2) / b0
        J_used = J_hat if M[MN_ADAPT, b] != 0.0 else M[MN_J0, b]
        T[TAU, b] = J_used * v - M[MN_K0, b] * (x1 - x3)
        T[E2, b], T[E4, b], T[V, b], T[J_USED, b] = e2, e4, v, J_used
        T[NORM, b] = 1.0 / (1.0 + T[E2H, b])
        dZ[of, b] = Z[of + 1, b]
        dZ[of + 1, b] = ddf1
        dZ[of + 2, b] = df2
    for b in range(B):  # inertia_rate, its projection a select
        J_hat, rate = Z[of + 3, b], -M[MN_JG, b] * T[E4, b] * T[V, b]
        pinned = ((J_hat <= M[MN_JMIN, b]) & (rate < 0.0)) | (
            (J_hat >= M[MN_JMAX, b]) & (rate > 0.0)
        )
        dZ[of + 3, b] = 0.0 if pinned | (M[MN_ADAPT, b] == 0.0) else rate
    if P.mn_pe or P.mn_obs:  # applied_accelerations: B with the torque the drive applies
        for b in range(B):
            tau = min(P.max_torque[b], max(-P.max_torque[b], T[TAU, b]))
            T[B_NOM, b] = (M[MN_K0, b] * (X[0, b] - X[2, b]) + tau) / T[J_USED, b]
    if P.mn_pe:
        batch_prediction_error(X, Z, P, W, dZ, o_pe)
    else:
        for j in range(nb):  # model_neural_rates: dW/dt = Gamma (phi e / (1 + phi'phi) - sigma W)
            for b in range(B):
                norm, sigma = T[NORM, b], M[MN_SIGMA, b]
                dZ[o1 + j, b] = P.gamma1[b] * (phi[j, b] * T[E2, b] * norm - sigma * Z[o1 + j, b])
                dZ[o2 + j, b] = P.gamma2[b] * (phi[j, b] * T[E4, b] * norm - sigma * Z[o2 + j, b])
    if P.mn_obs:  # observer_rates
        for b in range(B):
            lo = M[MN_LO, b]
            dZ[o_dob, b] = lo * (X[1, b] - Z[o_dob, b])
            dZ[o_dob + 1, b] = lo * (T[A_NOM, b] + T[E1H, b] - Z[o_dob + 1, b])
            dZ[o_dob + 2, b] = lo * (X[3, b] - Z[o_dob + 2, b])
            dZ[o_dob + 3, b] = lo * (T[B_NOM, b] + T[N2A, b] - Z[o_dob + 3, b])


@jit_inline
def batch_prediction_error(
    X: np.ndarray, Z: np.ndarray, P: BatchParams, W: BatchWork, dZ, o: int
) -> None:  # fmt: skip
    """``controllers.model_neural.prediction_error_rates`` per point, the same sums in the same
    order (each over its index from 0.0; dP/dt's upper triangle, mirrored); the states from
    Z[o]: z2, Af, z4, Bf, phif (nb), P1, P2 (nb x nb each)."""
    B = np.uint64(Z.shape[1])
    nb = P.nb
    phi, T, M, G, ROW = W.phi, W.tmp, P.mn, W.G, W.ROW
    for b in range(B):  # learning_targets and the filters of x2, A, x4 and B
        lam = M[MN_LAM, b]
        T[Y1, b] = lam * (X[1, b] - Z[o, b]) - Z[o + 1, b]
        T[Y2, b] = lam * (X[3, b] - Z[o + 2, b]) - Z[o + 3, b]
        dZ[o, b] = lam * (X[1, b] - Z[o, b])
        dZ[o + 1, b] = lam * (T[A_NOM, b] - Z[o + 1, b])
        dZ[o + 2, b] = lam * (X[3, b] - Z[o + 2, b])
        dZ[o + 3, b] = lam * (T[B_NOM, b] - Z[o + 3, b])
        T[M2, b] = 1.0
    of = o + 4
    for j in range(nb):
        for b in range(B):
            dZ[of + j, b] = M[MN_LAM, b] * (phi[j, b] - Z[of + j, b])
            T[M2, b] += Z[of + j, b] * Z[of + j, b]
    for i in range(2):
        ow = 4 + i * nb
        op = of + nb + i * nb * nb
        for b in range(B):
            T[EPS, b] = -(T[Y1, b] if i == 0 else T[Y2, b])
        for j in range(nb):
            for b in range(B):
                T[EPS, b] += Z[ow + j, b] * Z[of + j, b]
        for a in range(nb):
            for b in range(B):
                G[a, b] = 0.0
        for c in range(nb):  # G = P phif
            for a in range(nb):
                for b in range(B):
                    G[a, b] += Z[op + a * nb + c, b] * Z[of + c, b]
        for a in range(nb):
            for b in range(B):
                dZ[ow + a, b] = -G[a, b] * T[EPS, b] / T[M2, b]
            for c in range(a, nb):
                for b in range(B):
                    ROW[c, b] = 0.0
            for k in range(nb):  # ROW = (P P)[a, a:]
                for c in range(a, nb):
                    for b in range(B):
                        ROW[c, b] += Z[op + a * nb + k, b] * Z[op + k * nb + c, b]
            for c in range(a, nb):
                for b in range(B):
                    P_ac = Z[op + a * nb + c, b]
                    rate = M[MN_BETA, b] * (P_ac - ROW[c, b] / M[MN_P0, b])
                    rate = rate - G[a, b] * G[c, b] / T[M2, b]
                    dZ[op + a * nb + c, b] = rate
                    dZ[op + c * nb + a, b] = rate


@jit_inline
def batch_plant(
    t: float, t_step: float, hrow: int, Z: np.ndarray, P: BatchParams, W: BatchWork, dZ
) -> None:  # fmt: skip
    """dZ[0:4]: ``plant.plant_rhs`` per point under the applied torque T[TAU], with the
    torques of ``loops.single_link.measure`` (held random torques, then the deterministic ones
    of ``uncertainty.torques_at``) and the parameters of ``uncertainty.plant_at``."""
    B = np.uint64(Z.shape[1])
    T = W.tmp
    if P.law == MODEL_NEURAL and not P.held:  # the law's sin x1 of the same x1: the same bits
        for b in range(B):
            T[SIN, b] = T[SQ, b]
    else:
        for b in range(B):  # trig.fsin: the series for every point, then libm beyond LIMIT
            T[SIN, b] = sincos_core(Z[0, b])[0]
        sin_fixup(Z[0], T[SIN])
    n_dist = P.dist_kind.shape[0]
    for b in range(B):  # loops.single_link.measure: d = 0.0 + uncertainty.torques_at
        T[D_L, b] = 0.0
        T[D_M, b] = 0.0
    for i in range(n_dist):  # uncertainty.torques_at, row by row
        row = D_L if P.dist_ch[i] == 0 else D_M
        if P.dist_kind[i] == STEP:
            for b in range(B):
                size = P.dist_abc[i, 1, b]
                T[row, b] += size if t_step >= P.dist_abc[i, 0, b] else 0.0
        else:  # a sin(w t + c) with trig.fsin
            term_sines(P.dist_abc[i], t, T[TRIG])
            for b in range(B):
                T[row, b] += P.dist_abc[i, 0, b] * T[TRIG, b]
    # the torques as measure sums them: d = held (or 0.0), then d += torques_at's sum
    if not P.held:
        for b in range(B):
            T[D_L, b] = 0.0 + T[D_L, b]
            T[D_M, b] = 0.0 + T[D_M, b]
    elif n_dist > 0:
        for b in range(B):
            T[D_L, b] = W.H[hrow, 4, b] + T[D_L, b]
            T[D_M, b] = W.H[hrow, 5, b] + T[D_M, b]
    else:
        for b in range(B):
            T[D_L, b] = W.H[hrow, 4, b]
            T[D_M, b] = W.H[hrow, 5, b]
    n_terms = P.term_kind.shape[0]
    if n_terms == 0:
        for b in range(B):  # plant.plant_rhs, eq. (1)
            spring = P.k[b] * (Z[0, b] - Z[2, b])
            gravity_torque = P.m[b] * P.g[b] * P.l[b] * T[SIN, b]
            dZ[0, b] = Z[1, b]
            dZ[1, b] = (T[D_L, b] - gravity_torque - spring) / P.D[b]
            dZ[2, b] = Z[3, b]
            dZ[3, b] = (T[TAU, b] + T[D_M, b] + spring) / P.J[b]
        return
    for r in range(R_D, R_K + 1):  # uncertainty.plant_at: p(t) = p0 (1 + sum of the terms)
        for b in range(B):
            T[r, b] = 1.0
    for i in range(n_terms):
        batch_term(P.term_kind[i], P.term_abc[i], t, t_step, T[R_D + P.term_which[i]], T[TRIG])
    for b in range(B):  # plant.plant_rhs with plant_at's parameters
        D, J = P.D[b] * T[R_D, b], P.J[b] * T[R_J, b]
        m, l, k = P.m[b] * T[R_M, b], P.l[b] * T[R_L, b], P.k[b] * T[R_K, b]
        spring = k * (Z[0, b] - Z[2, b])
        gravity_torque = m * P.g[b] * l * T[SIN, b]
        dZ[0, b] = Z[1, b]
        dZ[1, b] = (T[D_L, b] - gravity_torque - spring) / D
        dZ[2, b] = Z[3, b]
        dZ[3, b] = (T[TAU, b] + T[D_M, b] + spring) / J


@jit_inline
def term_sines(abc: np.ndarray, t: float, S: np.ndarray) -> None:
    """S[b] = trig.fsin(abc[1, b] t + abc[2, b]): the series for every point, then libm for
    the arguments beyond trig.LIMIT."""
    B = np.uint64(S.shape[0])
    for b in range(B):
        S[b] = sincos_core(abc[1, b] * t + abc[2, b])[0]
    for b in range(B):
        x = abc[1, b] * t + abc[2, b]
        if not abs(x) <= LIMIT:
            S[b] = np.sin(x)


@jit_inline
def batch_term(
    kind: int, abc: np.ndarray, t: float, t_step: float, out: np.ndarray, S: np.ndarray
) -> None:  # fmt: skip
    """out[b] += ``uncertainty._term`` of a parameter term of kind ``kind`` whose a, b, c are
    abc[:, b], for every point b (S: scratch for a drift's sines)."""
    B = np.uint64(out.shape[0])
    if kind == DRIFT:
        term_sines(abc, t, S)
        for b in range(B):
            out[b] += abc[0, b] * S[b]
        return
    for b in range(B):
        a, bb, c = abc[0, b], abc[1, b], abc[2, b]
        if kind == STEP:
            d = bb if t_step >= a else 0.0
        else:
            d = c * min(1.0, max(0.0, (t - a) / (bb - a)))
        out[b] += d


@jit_inline
def batch_accumulate(
    t: float, first: bool, ss_from: np.ndarray, acc: np.ndarray, E: np.ndarray, TAU: np.ndarray
) -> None:  # fmt: skip
    """``metrics.accumulate`` of the samples (t, E[b], TAU[b]) into acc[:, b] for every point,
    without branches on the point (the metrics of a point that diverged are dropped: its lane
    may go on accumulating garbage)."""
    B = np.uint64(acc.shape[1])
    if not first:  # every point has the same sample count
        for b in range(B):
            e, tau = E[b], TAU[b]
            ae = abs(e)
            h = t - acc[mt.T_PREV, b]
            ae0 = abs(acc[mt.E_PREV, b])
            acc[mt.ITAE, b] += 0.5 * h * (acc[mt.T_PREV, b] * ae0 + t * ae)
            acc[mt.IAE, b] += 0.5 * h * (ae0 + ae)
            acc[mt.ISE, b] += 0.5 * h * (acc[mt.E_PREV, b] ** 2 + e * e)
            acc[mt.ENERGY, b] += 0.5 * h * (acc[mt.TAU_PREV, b] ** 2 + tau * tau)
            acc[mt.TV, b] += abs(tau - acc[mt.TAU_PREV, b])
    for b in range(B):
        e, tau = E[b], TAU[b]
        ae = abs(e)
        acc[mt.MAX_E, b] = max(acc[mt.MAX_E, b], ae)
        ss = acc[mt.MAX_SS, b]
        acc[mt.MAX_SS, b] = max(ss, ae) if t >= ss_from[b] else ss
        acc[mt.MAX_TAU, b] = max(acc[mt.MAX_TAU, b], abs(tau))
        acc[mt.T_PREV, b], acc[mt.E_PREV, b], acc[mt.TAU_PREV, b] = t, e, tau
        acc[mt.COUNT, b] += 1


@jit_inline
def stop_lane(b, status: int, k: int, Z: np.ndarray, W) -> None:
    """Lane b is done at step k with ``status``: keep its state (its lane goes on, unread)."""
    W.active[b] = 0
    W.status[b] = status
    W.steps[b] = k
    for i in range(Z.shape[0]):
        W.kept[i, b] = Z[i, b]


@jit_inline
def batch_observe(t: float, k: int, Z: np.ndarray, Rs: np.ndarray, P: BatchParams, W) -> int:
    """The metrics of stage 1 of step k (``loops.single_link.observe``: e1 = z[0] - r[0] and
    the applied torque), then the scalar loop's error_beyond; returns how many lanes stopped."""
    B = np.uint64(Z.shape[1])
    for b in range(B):
        W.tmp[E1, b] = Z[0, b] - Rs[0, b]
    batch_accumulate(t, k == 0, P.ss_from, W.acc, W.tmp[E1], W.tmp[TAU])
    stopped = 0
    for b in range(B):
        if W.active[b] != 0 and not W.acc[mt.MAX_E, b] <= P.error_bound[b]:
            stop_lane(b, ERROR_BOUND, k, Z, W)
            stopped += 1
    return stopped


def _part(*args):
    raise TypeError("the batched loop runs only as a plant family's loop (batch_loop)")


# the names of the parts in _batch_steps; each family's loop has its own (``batch_loop``)
references = rhs = observe = _part


def _batch_steps(
    Z: np.ndarray, k_start: int, k_stop: int, n_steps: int, dt: float, P, W,
) -> int:  # fmt: skip
    """Advance every point over steps k_start..k_stop-1; when k_stop is n_steps, also observe
    t_n (the final metrics sample of ``simulation.simulate``). W.H[k - k_start] holds the
    random signals of step k (with P.held). Returns how many points are still bounded.

    The family's parts: ``references(t, P, R, stages)`` fills W.R, ``rhs(t, t_step, hrow, Z,
    Rs, P, W, dZ)`` is a stage, ``observe(t, k, Z, Rs, P, W)`` the metrics of its first stage
    (returning how many lanes it stopped). Every stage, the first included, goes through the
    one call of ``rhs`` below, and the final sample is a last pass that stops after its first
    stage: each inlined copy of the right-hand side is another type inference and
    optimisation at compile time."""
    nz, B = Z.shape[0], np.uint64(Z.shape[1])
    K0, Ks, zn, zs = W.K0, W.Ks, W.zn, W.zs
    n_active = 0
    for b in range(B):
        n_active += W.active[b]
    last = k_stop + 1 if k_stop == n_steps else k_stop
    for k in range(k_start, last):
        if n_active == 0:
            break
        t = k * dt
        final = k == n_steps
        references(t, P, W.R, not final)
        for s in range(N_STAGES):
            if s == 0:
                arg, out, Rs, ts = Z, K0, W.R[0], t
            else:
                h_a, h_b = RK4_A[s, s - 1] * dt, RK4_B[s - 1] * dt
                if s == 1:  # zn = Z, then zn += h_b K0 (the scalar loop's), in one pass
                    for i in range(nz):
                        for b in range(B):
                            zn[i, b] = Z[i, b] + h_b * K0[i, b]
                            zs[i, b] = Z[i, b] + h_a * K0[i, b]
                else:
                    for i in range(nz):
                        for b in range(B):
                            zn[i, b] += h_b * Ks[i, b]
                            zs[i, b] = Z[i, b] + h_a * Ks[i, b]
                arg, out, Rs, ts = zs, Ks, W.R[1] if s < 3 else W.R[2], t + RK4_C[s] * dt
            rhs(ts, t, k - k_start, arg, Rs, P, W, out)
            if s > 0:
                continue
            n_active -= observe(t, k, Z, Rs, P, W)
            if final:
                break
        if final:
            break
        h_b = RK4_B[N_STAGES - 1] * dt
        bad = W.bad
        for b in range(B):
            bad[b] = 0.0
        for i in range(nz):
            for b in range(B):
                z = zn[i, b] + h_b * Ks[i, b]
                Z[i, b] = z
                bad[b] += 0.0 if abs(z) <= P.bound[b] else 1.0  # also catches NaN
        for b in range(B):
            if bad[b] > 0.0 and W.active[b] != 0:  # diverged at this step: keep its state
                stop_lane(b, DIVERGED, k + 1, Z, W)
                n_active -= 1
    if k_stop < n_steps:
        return n_active
    for b in range(B):
        if W.active[b] != 0:
            W.steps[b] = n_steps
        else:  # the state it diverged with (the lane went on, unread)
            for i in range(nz):
                Z[i, b] = W.kept[i, b]
    return n_active


def batch_loop(references: Any, rhs: Any, observe: Any, name: str = BATCH_LOOP_NAME) -> Any:
    """The batched loop compiled with a family's parts: ``_batch_steps`` with them as its
    globals (as ``loops.rk4.loop`` makes the scalar loop of each plant family). ``name`` is its
    name in numba's cache, which must differ between loops of the same arguments' types."""
    names = dict(_batch_steps.__globals__, references=references, rhs=rhs, observe=observe)
    fn = types.FunctionType(_batch_steps.__code__, names, name)
    fn.__qualname__, fn.__doc__ = name, _batch_steps.__doc__
    return jit_batch(fn)


def for_law(part: Any, law: int) -> Any:
    """The inlined part ``part`` with its global LAW bound to ``law`` (the module's other
    globals as they are now: call this after the last part it calls is defined)."""
    f = part.py_func
    names = dict(f.__globals__, LAW=law)
    fn = types.FunctionType(f.__code__, names, f.__name__, f.__defaults__, f.__closure__)
    fn.__qualname__, fn.__doc__ = f.__qualname__, f.__doc__
    return jit_inline(fn)


def batch_loops(family: str, references: Any, rhs: Any, observe: Any, laws: Any) -> dict:
    """A family's batched loops, one per law of ``laws``, each compiled on its first use:
    {law: loop}, the loop named ``batch_run_<family>_<law>`` in numba's cache."""
    return {
        law: batch_loop(
            references,
            for_law(rhs, law),
            observe,
            f"{BATCH_LOOP_NAME}_{family}_{LAW_NAMES[law].replace('-', '_')}",
        )
        for law in laws
    }


# the single link's, by law (``BatchParams.law``)
batch_runs = batch_loops(
    "link", batch_references, batch_rhs, batch_observe, (NEURAL, PD, MODEL_NEURAL, NONE, EXACT)
)


# BatchParams fields shared by every point (the rest have the points as their last axis)
SHARED = frozenset({"shared_ref", "net_kind", "order", "nb", "term_which", "term_kind",
                    "dist_ch", "dist_kind", "saturated", "law", "held", "mn_pe", "mn_ref",
                    "mn_obs", "n_coulomb", "mn_ref_shared"})  # fmt: skip
# BatchWork fields that carry a point's state from step to step (the rest are scratch)
CARRIED = ("active", "status", "steps", "acc", "kept")


def compact(Z: np.ndarray, P: Any, W: Any, keep: np.ndarray, shared=SHARED, work=None):
    """(Z, P, W) of the lanes ``keep`` only (a lane's arithmetic does not depend on its
    neighbours, so its bits do not change). ``shared``: the fields of P that every point
    shares; ``work(P)``: new work arrays of the family for the lanes of P (default: the
    single link's)."""
    B = Z.shape[1]

    def take(name: str, a):
        if name in shared:
            return a
        if not (isinstance(a, np.ndarray) and a.shape[-1] == B):
            raise AssertionError(f"{type(P).__name__}.{name} is neither shared nor per point")
        return np.ascontiguousarray(a[..., keep])

    P2 = type(P)(*(take(n, getattr(P, n)) for n in type(P)._fields))
    W2 = work(P2) if work else new_work(Z.shape[0], W.phi.shape[0], keep.size, W.H.shape[0])
    for name in CARRIED:
        getattr(W2, name)[...] = getattr(W, name)[..., keep]
    return np.ascontiguousarray(Z[:, keep]), P2, W2


def new_work(nz: int, nb: int, B: int, held_rows: int = 0) -> BatchWork:
    """The work arrays of a batch of B points; ``held_rows``: the rows of W.H (the steps of
    the longest chunk, plus one for the final sample; 0 without held signals)."""
    acc = np.zeros((mt.N_ACC, B))
    acc[mt.MAX_SS] = -1.0
    return BatchWork(
        np.zeros((nz, B)), np.zeros((nz, B)), np.zeros((nz, B)), np.zeros((nz, B)),
        np.zeros((3, 5, B)), np.zeros((nb, B)), np.zeros((N_TMP, B)), np.ones(B, dtype=np.int64),
        np.full(B, OK, dtype=np.int64), np.zeros(B, dtype=np.int64), acc, np.zeros(B),
        np.zeros((nz, B)), np.zeros((4, B)), np.zeros((held_rows, 6, B)), np.zeros((4, B)),
        np.zeros((nb, B)), np.zeros((nb, B)),
    )  # fmt: skip
