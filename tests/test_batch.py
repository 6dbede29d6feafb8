"""The batched loop (fjm_cli.loops.batched): every point equals its scalar run to the last bit,
divergence included, and sweeps give the same rows batched or not."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PAPER_CNN, short
from typer.testing import CliRunner

from fjm_cli.cli.main import app
from fjm_cli.io.config import validate
from fjm_cli.sim import batch
from fjm_cli.sim.simulation import simulate


def varied(
    n: int, seed: int, rbf: bool = False, shared_ref: bool = True, drift: bool = False,
    error_bound: bool = False, torques: bool = False, held: bool = False,
) -> list:  # fmt: skip
    """n experiments of one structure with every parameter drawn; some diverge (a link offset
    at t = 0 makes the paper's controller diverge within a second: 0.05 rad the CNN, 1 rad
    the RBF)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        e = short(PAPER_CNN, 1.5, steady_state_from=0.5)
        e["name"] = f"p{i}"
        e["controller"]["gains"] = {f"k{j}": float(rng.uniform(0.8, 3.0)) for j in (1, 2, 3, 4)}
        e["controller"].setdefault("adaptation", {})["leakage"] = float(rng.uniform(0.01, 0.5))
        e["plant"] = {
            "stiffness": float(rng.uniform(6.0, 9.0)),
            "initial_state": [(1.0 if rbf else 0.05) if i % 4 == 3 else 0.0, 0.0, 0.0, 0.0],
        }
        if rbf:
            e["controller"]["approximator"] = {
                "kind": "rbf", "nodes": 5, "width": float(rng.uniform(1.0, 2.0)),
                "centers": float(rng.uniform(-0.2, 0.2)),
            }  # fmt: skip
        if drift:  # time-varying parameters, drawn per point, the same kinds in each
            e["uncertainty"] = {
                "parameters": {
                    "stiffness": {
                        "drift": {"amplitude": float(rng.uniform(0.0, 0.4)), "frequency": 0.7},
                        "ramps": [
                            {"start": 0.2, "stop": 0.9, "change": float(rng.uniform(-0.3, 0.3))}
                        ],
                    },
                    "mass": {"steps": [{"time": float(rng.uniform(0.1, 1.0)), "change": 0.5}]},
                }
            }
        if torques:  # deterministic torques and a torque limit, drawn per point
            e["uncertainty"] = {
                "disturbances": {
                    "link": {"sines": [{"amplitude": float(rng.uniform(0.0, 0.02)),
                                        "frequency": float(rng.uniform(1.0, 5.0))}],
                             "steps": [{"time": float(rng.uniform(0.1, 1.0)), "value": 0.01}]},
                    "motor": {"steps": [{"time": 0.5, "value": float(rng.uniform(-0.05, 0.05))}]},
                },
                "actuator": {"max_torque": float(rng.uniform(0.3, 2.0))},
            }  # fmt: skip
        if held:  # sensor noise and a random motor torque, each point its own streams
            unc = e.setdefault("uncertainty", {})
            unc["noise"] = {
                "std": [float(rng.uniform(0.0, 2e-4)), 0.0, float(rng.uniform(0.0, 2e-4)), 1e-3],
                "seed": i + 7,
            }
            unc.setdefault("disturbances", {}).setdefault("motor", {})["random"] = {
                "std": float(rng.uniform(0.0, 0.01)),
                "bandwidth": 30.0,
                "seed": 100 + i,
            }
        if error_bound and i % 3 == 1:  # a tracking-error bound some points cross, at times
            e["simulation"]["error_bound"] = float(rng.uniform(0.02, 0.033))
        if not shared_ref:
            e["reference"] = {
                "kind": "multisine",
                "terms": [
                    {"amplitude": float(rng.uniform(0.1, 0.3)), "frequency": 1.0},
                    {"amplitude": 0.05, "frequency": float(rng.uniform(2.0, 4.0)), "phase": 0.3},
                ],
            }
        out.append(validate(e))
    return out


def batched_as_scalar(exps: list, kind: str | None = None) -> list:
    """The batch's metrics, checked: the points share one batch key (whose first element is
    ``kind``, if given), every point equals its scalar run to the last bit, and some points
    diverged while others did not. Returns the metrics."""
    keys = {batch.batch_key(e) for e in exps}
    assert len(keys) == 1 and None not in keys  # what a sweep of them would batch
    if kind is not None:
        assert next(iter(keys))[0] == kind
    got = batch.run_batch(exps)
    assert got == [simulate(e, record=False).metrics for e in exps]  # every metric, bit for bit
    assert {m["status"] for m in got} == {"ok", "diverged"}  # neighbours unharmed
    return got


@pytest.mark.parametrize(
    ("rbf", "shared_ref", "drift", "error_bound", "torques", "held"),
    [(False, True, False, False, False, False), (False, False, False, False, False, False),
     (True, True, False, False, False, False), (False, True, True, False, False, False),
     (False, True, False, True, False, False), (False, True, False, False, True, False),
     (False, True, False, False, False, True), (True, True, True, False, True, True)],
    ids=["cnn", "refs", "rbf", "varying-parameters", "error-bound", "torques", "noise-random",
         "rbf-everything"],
)  # fmt: skip
def test_every_point_is_its_scalar_run_to_the_last_bit(
    rbf, shared_ref, drift, error_bound, torques, held
):
    got = batched_as_scalar(varied(12, 1, rbf, shared_ref, drift, error_bound, torques, held))
    assert len({m["diverged_at"] for m in got if m["status"] == "diverged"}) > 1
    if error_bound:
        assert {m["reason"] for m in got if m["status"] == "diverged"} >= {"error bound"}


@pytest.mark.parametrize(
    ("shared_ref", "drift", "torques", "held"),
    [
        (True, False, False, False),
        (False, False, False, False),
        (True, True, False, False),
        (True, False, True, False),
        (True, False, True, True),
    ],
    ids=["pd", "pd-refs", "pd-varying-parameters", "pd-torques", "pd-torques-noise-random"],
)
def test_pd_points_are_their_scalar_runs_to_the_last_bit(shared_ref, drift, torques, held):
    """The PD (controllers.pd) in the batched loop: gains, plant, reference, drifts, torques
    and a torque limit drawn per point; a point in four has a divergence bound its motor speed
    crosses, so lanes stop at their own times."""
    rng = np.random.default_rng(4)
    exps = []
    for i, e in enumerate(varied(12, 5, False, shared_ref, drift, False, torques, held)):
        d = e.to_dict()
        d["controller"] = {"kind": "pd", "kp": float(rng.uniform(0.5, 40.0)),
                           "kd": float(rng.uniform(0.05, 4.0))}  # fmt: skip
        d["plant"]["link_inertia"] = float(rng.uniform(1.0e-3, 2.0e-3))
        if i % 4 == 3:
            d["simulation"]["divergence_bound"] = float(rng.uniform(0.3, 0.6))
        exps.append(validate(d))
    batched_as_scalar(exps, "pd")


@pytest.mark.parametrize(
    ("rbf", "shared_ref", "drift", "torques", "held", "law", "inputs", "observer", "same_inputs"),
    [
        (False, True, False, False, False, "tracking", "state", False, False),
        (False, False, True, False, False, "tracking", "state", False, False),
        (True, True, False, True, False, "tracking", "state", False, False),
        (False, True, False, True, True, "tracking", "state", False, False),
        (False, True, False, True, False, "prediction-error", "reference", False, False),
        (False, False, False, False, True, "prediction-error", "reference", True, False),
        (True, True, True, True, False, "prediction-error", "state", False, False),
        (True, True, False, False, False, "prediction-error", "reference", True, False),
        (False, True, True, True, True, "tracking", "state", True, False),
        (False, True, False, True, True, "prediction-error", "reference", True, True),
        (True, True, True, False, False, "tracking", "reference", False, True),
        (False, False, False, False, False, "prediction-error", "reference", False, True),
    ],
    ids=["model-cnn", "model-cnn-refs-varying-parameters", "model-rbf-torques",
         "model-cnn-torques-noise-random", "learning-cnn-torques",
         "learning-cnn-observer-refs-noise", "learning-rbf-state-everything",
         "learning-rbf-observer", "model-cnn-observer-everything",
         "learning-cnn-one-reference-basis", "model-rbf-one-reference-basis",
         "learning-cnn-same-inputs-refs"],
)  # fmt: skip
def test_model_neural_points_are_their_scalar_runs_to_the_last_bit(
    rbf, shared_ref, drift, torques, held, law, inputs, observer, same_inputs
):
    """model-neural (controllers.model_neural) in the batched loop, either law, on the state or
    on the reference, with or without the observer: gains, sigma, Gamma, the learning filters,
    forgetting and p0, input scales, Coulomb velocity, filter time, plant and reference drawn
    per point, half the points adapt their inertia (with bounds that the projection reaches);
    a point in four has a tracking-error bound, and with the tracking law another a divergence
    bound that the filters' transient crosses, so lanes stop at their own times. With
    ``same_inputs`` every point has the same input scales and Coulomb velocity: on a shared
    reference, the batch then evaluates the reference's tanh once, for point 0."""
    rng = np.random.default_rng(6)
    exps = []
    for i, e in enumerate(varied(12, 7, False, shared_ref, drift, False, torques, held)):
        d = e.to_dict()
        d["controller"] = {
            "kind": "model-neural",
            "gains": {f"k{j}": float(rng.uniform(0.8, 3.0)) for j in (1, 2, 3, 4)},
            "input_scales": [float(rng.uniform(0.2, 1.0)) for _ in range(3)]
            + [float(rng.uniform(1.0, 3.0))],
            "adaptation": {"law": law,
                           "gamma": [float(rng.uniform(50.0, 500.0)) for _ in range(2)],
                           "sigma": float(rng.uniform(0.05, 0.5)),
                           "bandwidth": float(rng.uniform(10.0, 40.0)),
                           "beta": float(rng.uniform(0.5, 4.0)),
                           "p0": float(rng.uniform(10.0, 1000.0))},
            "filter_time": float(rng.uniform(0.005, 0.02)),
            "network_inputs": inputs,
            "coulomb_terms": 3,
            "coulomb_velocity": float(rng.uniform(0.001, 0.01)),
        }  # fmt: skip
        if same_inputs:
            d["controller"].update(input_scales=[0.5, 0.8, 0.5, 2.0], coulomb_velocity=0.004)
        if observer:
            d["controller"]["observer"] = {"bandwidth": float(rng.uniform(10.0, 40.0))}
        if rbf:
            d["controller"]["approximator"] = {
                "kind": "rbf", "nodes": 4, "width": float(rng.uniform(0.5, 1.5)),
                "centers": float(rng.uniform(-0.5, 0.5)),
            }  # fmt: skip
        if i % 2:
            d["controller"]["adaptive_inertia"] = {
                "gain": float(rng.uniform(1.0, 50.0)), "lower": 0.2, "upper": 0.22,
            }  # fmt: skip
        d["plant"]["initial_state"] = [0.0, 0.0, 0.0, 0.0]
        d["simulation"]["error_bound"] = float(rng.uniform(1e-3, 0.03)) if i % 4 == 1 else None
        if i % 4 == 3 and law == "tracking":
            d["simulation"]["divergence_bound"] = float(rng.uniform(20.0, 1000.0))
        exps.append(validate(d))
    once = batch._params(exps)[0].mn_ref_shared
    assert once == (same_inputs and shared_ref and inputs == "reference")
    got = batched_as_scalar(exps, "model-neural")
    assert len({m["diverged_at"] for m in got if m["status"] == "diverged"}) > 1


def test_model_neural_inertia_reaches_its_bounds_in_the_batch():
    """The adaptive inertia's projection (inertia_rate) is exercised: J_hat at t_n of every
    point, some held at a bound, equals its scalar run's."""
    exps = []
    for i, (lower, upper) in enumerate([(0.2, 0.21), (0.215, 0.3), (0.1, 0.9), (0.05, 0.216)]):
        d = short(PAPER_CNN, 1.5, steady_state_from=0.5)
        d["name"] = f"j{i}"
        d["controller"] = {
            "kind": "model-neural",
            "adaptive_inertia": {
                "gain": 200.0,
                "initial": lower if i % 2 else upper,
                "lower": lower,
                "upper": upper,
            },
        }
        exps.append(validate(d))  # fmt: skip
    assert len({batch.batch_key(e) for e in exps}) == 1
    from fjm_cli.loops.batched import MODEL_NEURAL, batch_runs, new_work

    P, Z = batch._params(exps)
    assert P.law == MODEL_NEURAL
    batch_run = batch_runs[P.law]
    W = new_work(Z.shape[0], P.nb, len(exps))
    n = exps[0].simulation.n_steps
    batch_run(Z, 0, n, n, exps[0].simulation.dt, P, W)
    J = Z[4 + 2 * P.nb + 3]  # J_hat of every point at t_n
    pinned = 0
    for b, e in enumerate(exps):
        ai = e.controller.adaptive_inertia
        r = simulate(e)
        assert J[b] == r.signals["J_hat"][-1]  # the scalar run's J_hat at t_n, to the bit
        # the projection stops the rate at a bound; an RK4 step may end just past it
        assert ai.lower - 2e-4 <= J[b] <= ai.upper + 2e-4
        pinned += min(abs(J[b] - ai.lower), abs(J[b] - ai.upper)) < 2e-4
        assert len(np.unique(r.signals["J_hat"])) > 2  # it did adapt
    assert pinned >= 2  # bounds were reached and held


@pytest.mark.parametrize("law", ["exact", "none"])
@pytest.mark.parametrize(
    ("shared_ref", "drift", "torques", "held"),
    [(True, False, False, False), (False, True, True, False), (True, False, True, True)],
    ids=["plain", "refs-varying-torques", "torques-noise-random"],
)  # fmt: skip
def test_exact_and_no_control_points_are_their_scalar_runs_to_the_last_bit(
    law, shared_ref, drift, torques, held
):
    """The exact-model limit (``controllers.exact``) and tau = 0 in the batched loop; a third of
    the points with a tracking-error bound they cross at their own times."""
    rng = np.random.default_rng(11)
    exps = []
    for i, e in enumerate(varied(12, 5, False, shared_ref, drift, False, torques, held)):
        d = e.to_dict()
        d["controller"] = {"kind": law}
        if law == "exact":
            d["controller"]["gains"] = {f"k{j}": float(rng.uniform(0.8, 3.0)) for j in (1, 2, 3, 4)}
        if i % 3 == 1:
            d["simulation"]["error_bound"] = float(rng.uniform(1e-5, 1e-3)) * (
                1.0 if law == "exact" else 100.0
            )
        exps.append(validate(d))
    batched_as_scalar(exps, law)


@pytest.mark.parametrize(
    ("held", "learning", "chain"),
    [(False, False, None), (True, False, None), (True, True, None), (True, False, "neural"),
     (False, False, "pd")],
    ids=["torques", "torques-noise-random", "learning-torques-noise-random",
         "chain-cnn-noise-random", "chain-pd-varying-links"],
)  # fmt: skip
def test_diverged_lanes_are_dropped_and_the_rest_keep_their_bits(
    monkeypatch, held, learning, chain
):
    """Once half the lanes have diverged the batch goes on with the others only
    (``loops.batched.compact``, checked every COMPACT_EVERY steps, here 500): every point
    still equals its scalar run (with held signals: each kept lane's stream goes on in
    order), and the batch did shrink. ``learning``: model-neural with the prediction-error
    law, the reference's inputs and the observer (its per-point constants and scratch go
    through the compaction too); ``chain``: the chain's batched loop with that controller."""
    from fjm_cli.loops import batched

    exps = varied(12, 3, torques=True, held=held)
    if chain:  # nine of twelve leave a divergence bound, at their times
        exps = chain_varied(12, 6, 2, chain, torques=True, drift=chain == "pd", held=held)
        for i in range(12):
            d = exps[i].to_dict()
            d["simulation"]["error_bound"] = None
            d["simulation"]["divergence_bound"] = 0.13 + 0.01 * i if i < 9 else 1e6
            exps[i] = validate(d)
    for i in range(12 if not chain else 0):
        d = exps[i].to_dict()
        if learning:
            d["controller"] = {"kind": "model-neural", "network_inputs": "reference",
                               "adaptation": {"law": "prediction-error", "p0": 50.0 + i},
                               "observer": {"bandwidth": 15.0 + i}}  # fmt: skip
        if i < 9:  # nine of twelve start off the reference (or cross a bound), at their times
            if learning:
                d["simulation"]["error_bound"] = 0.002 + 0.002 * i
            else:
                d["plant"]["initial_state"] = [0.04 + 0.01 * i, 0.0, 0.0, 0.0]
        exps[i] = validate(d)
    sizes = []

    def spy(Z, P, W, keep, *family):
        sizes.append(keep.size)
        return batched.compact(Z, P, W, keep, *family)

    monkeypatch.setattr(batch, "COMPACT_EVERY", 500)
    monkeypatch.setattr(batch, "compact", spy)
    got = batch.run_batch(exps)
    assert got == [simulate(e, record=False).metrics for e in exps]
    assert sizes and sizes[0] <= 6 and sizes == sorted(sizes, reverse=True) and sizes[-1] >= 1
    assert sum(m["status"] == "diverged" for m in got) >= 9


@pytest.mark.parametrize("chain", [False, True], ids=["single-link", "chain"])
def test_padded_and_aligned_lanes_keep_every_bit(monkeypatch, chain):
    """A batch of 13 points runs on 16 lanes (copies of the last point fill them up to a
    multiple of LANE_STEP), every array starting at an ALIGN-byte boundary, through a
    compaction (which pads again): every point equals its scalar run, with its own random
    streams, and the copies' results are not reported."""
    from fjm_cli.loops import batched

    if chain:  # nine of thirteen leave a divergence bound, at their times
        exps = chain_varied(13, 8, 2, "neural", torques=True, held=True)
        for i in range(13):
            d = exps[i].to_dict()
            d["simulation"]["error_bound"] = None
            d["simulation"]["divergence_bound"] = 0.13 + 0.01 * i if i < 9 else 1e6
            exps[i] = validate(d)
    else:
        exps = varied(13, 5, torques=True, held=True)
        for i in range(9):  # nine of thirteen start off the reference, at their times
            d = exps[i].to_dict()
            d["plant"]["initial_state"] = [0.04 + 0.01 * i, 0.0, 0.0, 0.0]
            exps[i] = validate(d)
    seen: list[tuple[int, bool]] = []
    loops = batch.bc.chain_batch_runs if chain else batch.batch_runs
    run = loops[batch.NEURAL]

    def spy(Z, k0, k1, n, dt, P, W):
        # (an empty array is never read, and numpy gives it no address of its own)
        arrays = [Z, *(a for a in (*P, *W) if isinstance(a, np.ndarray) and a.size)]
        seen.append((Z.shape[1], all(a.ctypes.data % batch.ALIGN == 0 for a in arrays)))
        return run(Z, k0, k1, n, dt, P, W)

    kept: list[int] = []

    def compact_spy(Z, P, W, keep, *family):
        kept.append(keep.size)
        return batched.compact(Z, P, W, keep, *family)

    monkeypatch.setattr(batch, "PAD_FROM", 2)
    monkeypatch.setattr(batch, "COMPACT_EVERY", 500)
    monkeypatch.setattr(batch, "compact", compact_spy)
    monkeypatch.setitem(loops, batch.NEURAL, spy)
    got = batch.run_batch(exps)
    assert got == [simulate(e, record=False).metrics for e in exps]  # every metric, bit for bit
    assert seen[0] == (16, True) and all(aligned for _, aligned in seen)
    assert kept and all(n % batch.LANE_STEP == 0 for n in kept)  # compacted, and padded again
    assert {m["status"] for m in got} == {"ok", "diverged"}


def chain_varied(
    n: int, seed: int, links: int = 2, control: str = "neural", refs: bool = False,
    torques: bool = False, drift: bool = False, held: bool = False,
) -> list:  # fmt: skip
    """n chain experiments of one structure (``configs/chain/2link-*``'s links, ``links`` of
    them) with the links, gains, leakage, bounds and torque limits drawn per point; a quarter
    has a small divergence bound and a quarter a tracking-error bound, so some points stop."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        link = {"mass": float(rng.uniform(0.7, 1.3)), "length": 1.0,
                "com_distance": float(rng.uniform(0.5, 1.0)), "inertia": 0.01,
                "stiffness": float(rng.uniform(70.0, 130.0)), "motor_inertia": 0.5}  # fmt: skip
        e: dict = {
            "name": f"c{i}",
            "plant": {"kind": "chain", "links": [dict(link) for _ in range(links)]},
            "reference": [{"kind": "sine", "amplitude": 0.2, "frequency": 1.0 + 0.5 * j}
                          for j in range(links)],
            "simulation": {"dt": 1e-4, "duration": 1.0, "steady_state_from": 0.5},
            "uncertainty": {"actuator": {"max_torque": [float(rng.uniform(5.0, 40.0))] * links}},
        }  # fmt: skip
        e["plant"]["links"][0]["initial_state"] = [float(rng.uniform(-0.05, 0.05)), 0, 0, 0]
        if control == "neural":
            e["controller"] = {
                "kind": "neural",
                "gains": {f"k{j}": float(rng.uniform(1.0, 3.0)) for j in (1, 2, 3, 4)},
                "approximator": {"kind": "chebyshev", "order": 3},
                "adaptation": {"gamma": [250.0] * 3, "leakage": float(rng.uniform(0.05, 0.3)),
                               "eta": 150.0, "alpha_init": 500.0, "alpha_min": 1.0},
            }  # fmt: skip
            if refs:  # an RBF network and references that differ per point
                e["controller"]["approximator"] = {
                    "kind": "rbf",
                    "nodes": 3,
                    "width": float(rng.uniform(1.0, 2.0)),
                }
        elif control == "pd":
            e["controller"] = {"kind": "pd", "kp": float(rng.uniform(50.0, 150.0)),
                               "kd": float(rng.uniform(5.0, 30.0))}  # fmt: skip
        elif control == "model-neural":  # configs/chain/2link-model-neural's, drawn
            e["controller"] = {
                "kind": "model-neural",
                "gains": {f"k{j}": float(rng.uniform(1.0, 3.0)) for j in (1, 2, 3, 4)},
                "approximator": {"kind": "rbf", "nodes": 3} if refs
                                else {"kind": "chebyshev", "order": 3},
                "input_scales": [float(rng.uniform(0.3, 0.7)), 0.5, 0.5, 2.0],
                "adaptation": {"gamma": [float(rng.uniform(100.0, 400.0)), 250.0],
                               "sigma": float(rng.uniform(0.05, 0.4))},
                "filter_time": float(rng.uniform(0.005, 0.02)),
                "adaptive_inertia": {"gain": float(rng.uniform(1.0, 20.0)), "lower": 0.45,
                                     "upper": 0.55} if i % 2 else None,
            }  # fmt: skip
        else:
            e["controller"] = {"kind": "none"}
        if refs:
            e["reference"][-1] = {
                "kind": "multisine", "offset": float(rng.uniform(-0.1, 0.1)),
                "terms": [{"amplitude": float(rng.uniform(0.05, 0.2)), "frequency": 1.0},
                          {"amplitude": 0.05, "frequency": 3.0, "phase": 0.3}],
            }  # fmt: skip
        if torques:  # deterministic torques on both channels, drawn per point
            e["uncertainty"]["disturbances"] = {
                "link": {"sines": [{"amplitude": float(rng.uniform(0.0, 2.0)), "frequency": 2.0}]},
                "motor": {"steps": [{"time": float(rng.uniform(0.1, 0.9)),
                                     "value": float(rng.uniform(-1.0, 1.0))}]},
            }  # fmt: skip
        if drift:  # time-varying links, on every link and on the last one alone
            e["uncertainty"]["parameters"] = {
                "mass": {"drift": {"amplitude": float(rng.uniform(0.0, 0.3)), "frequency": 2.0}},
                "stiffness": {"ramps": [{"start": 0.2, "stop": 0.8,
                                         "change": float(rng.uniform(-0.3, 0.3))}]},
            }  # fmt: skip
            e["uncertainty"]["links"] = [{} for _ in range(links)]
            e["uncertainty"]["links"][-1] = {
                "parameters": {"com_distance": {"steps": [{"time": float(rng.uniform(0.1, 0.9)),
                                                           "change": 0.2}]}},
                "disturbances": {"motor": {"sines": [{"amplitude": 0.5, "frequency": 4.0}]}},
            }  # fmt: skip
        if held:  # sensor noise and a random link torque, each point its own streams
            e["uncertainty"]["noise"] = {"std": [1e-4, 1e-3, 1e-4, 1e-3], "seed": i + 3}
            e["uncertainty"].setdefault("disturbances", {})["link"] = {
                "random": {"std": float(rng.uniform(0.0, 0.5)), "bandwidth": 30.0, "seed": 50 + i}
            }
        if i % 4 == 1:
            e["simulation"]["divergence_bound"] = float(rng.uniform(0.15, 0.3))
        if i % 4 == 2:
            e["simulation"]["error_bound"] = float(rng.uniform(0.02, 0.2))
        out.append(validate(e))
    return out


@pytest.mark.parametrize(
    ("links", "control", "refs", "torques", "drift", "held"),
    [(2, "neural", False, False, False, False), (2, "none", False, True, False, False),
     (2, "neural", True, True, False, False), (3, "neural", False, True, False, False),
     (3, "none", True, False, False, False), (2, "pd", False, False, False, False),
     (3, "pd", True, True, False, False), (2, "neural", False, False, True, False),
     (2, "pd", False, True, True, True), (3, "neural", True, False, False, True),
     (2, "model-neural", False, False, False, False), (3, "model-neural", True, True, True, True)],
    ids=["2link-cnn", "2link-none-torques", "2link-rbf-refs-torques", "3link-cnn-torques",
         "3link-none-refs", "2link-pd", "3link-pd-refs-torques", "2link-cnn-varying-links",
         "2link-pd-everything", "3link-rbf-refs-noise-random", "2link-model-neural",
         "3link-model-neural-rbf-everything"],
)  # fmt: skip
def test_chain_points_are_their_scalar_runs_to_the_last_bit(
    links, control, refs, torques, drift, held
):
    """The chain's batched loop (loops.batched_chain): every metric of every joint, the worst
    joint's and ``per_joint``, and every stop, equal to the scalar chain loop's."""
    exps = chain_varied(12, 4 + links, links, control, refs, torques, drift, held)
    got = batched_as_scalar(exps, "chain")
    assert all(len(m["per_joint"]["itae"]) == links for m in got if m["status"] == "ok")
    reasons = {m["reason"] for m in got if m["status"] == "diverged"}
    assert reasons <= {"state bound", "error bound"}
    assert "error bound" in reasons or held  # (with random torques the state bound comes first)


def test_without_noalias_the_same_bits():
    """The batched loop compiled without the private noalias flag (the fallback) agrees."""
    from numba import njit

    from fjm_cli.loops.batched import NEURAL, batch_runs, new_work

    batch_run = batch_runs[NEURAL]
    exps = varied(6, 2)
    P, Z = batch._params(exps)
    plain = njit(error_model="numpy", _nrt=False)(batch_run.py_func)
    results = []
    for fn in (batch_run, plain):
        W = new_work(Z.shape[0], P.nb, len(exps))
        z = Z.copy()
        n = exps[0].simulation.n_steps
        fn(z, 0, n, n, exps[0].simulation.dt, P, W)
        results.append((z, W.acc.copy(), W.steps.copy()))
    for a, b in zip(*results, strict=True):
        np.testing.assert_array_equal(a, b)


def test_each_law_has_a_batched_loop_of_its_own_that_warm_compiles():
    """One batched loop per plant family and law, each under its own name in numba's cache
    (two loops of the same argument types must not share a cache entry), and ``fjm warm``'s
    lists name exactly these loops; the families' names select all of a family's."""
    from fjm_cli.loops import batched as bl
    from fjm_cli.sim import warm

    link = {bl.LAW_NAMES[law] for law in bl.batch_runs}
    chain = {bl.LAW_NAMES[law] for law in batch.bc.chain_batch_runs}
    assert link == set(warm.BATCH_LAWS) and chain == set(warm.CHAIN_BATCH_LAWS)
    names = [f.py_func.__qualname__ for f in (*bl.batch_runs.values(),
                                              *batch.bc.chain_batch_runs.values())]  # fmt: skip
    assert len(set(names)) == len(link) + len(chain) and "batch_run_chain_pd" in names
    assert [warm.short_name(n) for n in warm.select(["batched-chain"])] == [
        f"batched-chain-{law}" for law in warm.CHAIN_BATCH_LAWS
    ]
    assert len(warm.select(["batched", "batched-neural"])) == len(link)


def test_run_many_batches_what_it_can_and_runs_the_rest_alone():
    chain = validate(
        {
            "plant": {"kind": "chain", "links": [{"mass": 1.0, "length": 1.0, "com_distance": 0.5,
                      "inertia": 0.1, "stiffness": 100.0, "motor_inertia": 0.5}]},
            "controller": {"kind": "model-neural"},
            "uncertainty": {"friction": {"link": {"viscous": 0.01}}},  # the scalar loop only
            "simulation": {"duration": 0.5, "steady_state_from": 0.1},
        }
    )  # fmt: skip
    noisy = short(PAPER_CNN, 0.5, steady_state_from=0.1)  # friction: the scalar loop only
    noisy["uncertainty"] = {"noise": {"std": [1e-4, 1e-3, 1e-4, 1e-3]},
                            "friction": {"link": {"viscous": 0.001}}}  # fmt: skip
    exps = [*varied(3, 3), chain, validate(noisy)]
    assert batch.batch_key(chain) is None and batch.batch_key(exps[-1]) is None
    assert batch.run_many(exps) == [simulate(e, record=False).metrics for e in exps]


def test_sweep_rows_are_the_same_batched_or_not(tmp_path):
    """Through the CLI: a sweep with diverging points and a failing one inside the batches."""
    import yaml

    src = tmp_path / "cnn.yaml"
    src.write_text(yaml.safe_dump(short(PAPER_CNN, 1.0, steady_state_from=0.5)))
    rows = {}
    for b in (1, 4):
        out = tmp_path / f"b{b}"
        r = CliRunner().invoke(
            app,
            ["sweep", str(src), "--param", "controller.gains.*=0.5:3.0:6",
             "--param", "plant.initial_state.0=0,0.05",
             "--param", "controller.adaptation.leakage=0.1,-1",
             "--batch", str(b), "--jobs", "1", "--out", str(out), "-q", "--no-plots"],
        )  # fmt: skip
        assert r.exit_code == 0, r.output
        rows[b] = (out / "results.csv").read_text()
    assert rows[1] == rows[4]
    assert ",diverged," in rows[4] and ",error," in rows[4] and ",ok," in rows[4]


@pytest.fixture
def lane_counts(monkeypatch) -> list[int]:
    """The number of lanes of every batched loop run from now on (``batch.run_batch``)."""
    lanes: list[int] = []
    real = batch.run_batch

    def counting(exps):
        lanes.append(len(exps))
        return real(exps)

    monkeypatch.setattr(batch, "run_batch", counting)
    return lanes


def test_a_chain_pd_gain_sweep_computes_its_jets_once():
    """Points that differ in kp and kd alone share the references and links: the PD's jets of
    the inverse dynamics are computed for point 0 and copied (``pd_shared``), the same bits."""
    exps = []
    for i, d in enumerate(chain_varied(12, 9, 2, "pd", torques=True)):
        e = chain_varied(1, 9, 2, "pd", torques=True)[0].to_dict()  # one draw of everything
        e["name"] = f"g{i}"
        e["controller"] = d.controller.model_dump()  # ... but each point's own gains
        e["simulation"] = d.simulation.model_dump()  # ... and bounds
        exps.append(validate(e))
    assert batch._chain_params(exps)[0].pd_shared
    assert not batch._chain_params(chain_varied(2, 9, 2, "pd"))[0].pd_shared
    batched_as_scalar(exps, "chain")


def test_chain_sweep_rows_are_the_same_batched_or_not(tmp_path, lane_counts):
    """Through the CLI: a two-link sweep (``configs/chain/2link-neural.yaml``) whose points
    run in the chain's batched loop, with points that cross the error bound and one whose
    link parameter fails validation, gives the rows of ``--batch 1``."""
    from pathlib import Path

    lanes = lane_counts
    src = Path(__file__).resolve().parents[1] / "configs" / "chain" / "2link-neural.yaml"
    rows = {}
    for b in (1, 8):
        out = tmp_path / f"b{b}"
        r = CliRunner().invoke(
            app,
            ["sweep", str(src), "--param", "controller.gains.*=0.5:3.0:4",
             "--param", "plant.links.1.mass=1.0,2.0,-1.0", "--set", "simulation.duration=0.5",
             "--set", "simulation.steady_state_from=0.2", "--set", "simulation.error_bound=0.125",
             "--batch", str(b), "--jobs", "1", "--out", str(out), "-q", "--no-plots"],
        )  # fmt: skip
        assert r.exit_code == 0, r.output
        rows[b] = (out / "results.csv").read_text()
    assert rows[1] == rows[8]
    assert ",diverged," in rows[8] and ",error," in rows[8] and ",ok," in rows[8]
    assert lanes and max(lanes) > 1  # the batched sweep did batch


def test_a_unit_of_work_is_one_batch_of_all_its_points(tmp_path, lane_counts):
    """Through the CLI: ``--batch 80`` runs 80 points as one batch of 80 lanes (a unit had been
    cut into batches of 16), ``--batch 200`` as MAX_LANES and the rest (memory stays bounded
    whatever the option says), with the same rows; the default unit is up to MAX_BATCH
    points, at least two units per job."""
    import yaml

    from fjm_cli.studies.sweep import batch_size

    lanes = lane_counts
    src = tmp_path / "cnn.yaml"
    src.write_text(yaml.safe_dump(short(PAPER_CNN, 0.05, steady_state_from=0.01)))
    rows = []
    for n in (80, 200):
        out = tmp_path / f"s{n}"
        r = CliRunner().invoke(
            app,
            ["sweep", str(src), "--param", "controller.gains.k1=1.0:3.0:200", "--batch", str(n),
             "--jobs", "1", "--out", str(out), "-q", "--no-plots"],
        )  # fmt: skip
        assert r.exit_code == 0, r.output
        rows.append((out / "results.csv").read_text())
    assert lanes == [80, 80, 40, batch.MAX_LANES, 200 - batch.MAX_LANES]
    assert rows[0] == rows[1]
    assert batch.MAX_BATCH == 64 and batch.MAX_LANES == 128
    assert batch_size(1000, 2) == 64 and batch_size(100, 2) == 25 and batch_size(3, 2) == 1
