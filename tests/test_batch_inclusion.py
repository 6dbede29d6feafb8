"""The batched loop by inclusion (issue 19): a point is batched only if every field it sets is
one the batched loop reads. Property: for random experiments across the fields of the
experiment file, a sweep in batches (``--batch 4``) and with ``--batch 1`` (the scalar loop)
give the same rows, through the command a user types."""

from __future__ import annotations

import csv
from pathlib import Path

import yaml
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from fjm_cli.cli.main import app
from fjm_cli.io.config import ExperimentError, validate
from fjm_cli.sim.batch import batch_key

runner = CliRunner()
pos = st.floats(0.3, 3.0)
small = st.floats(-0.2, 0.2)


@st.composite
def model_neural_fields(draw) -> dict:
    """model-neural's own fields: either law, reference inputs, the observer, and at times
    frozen weights (which run scalar)."""
    c: dict = {}
    if draw(st.booleans()):
        c["approximator"] = draw(
            st.sampled_from([{"kind": "chebyshev", "order": 2}, {"kind": "rbf", "nodes": 3}])
        )
    if draw(st.booleans()):
        c["adaptation"] = {"sigma": draw(st.floats(0.05, 0.5)), "gamma": [100.0, 300.0]}
    if draw(st.booleans()):
        c["input_scales"] = [draw(pos), 0.5, 0.5, 2.0]
    if draw(st.booleans()):
        c["filter_time"] = draw(st.floats(0.005, 0.02))
    if draw(st.booleans()):
        c["adaptive_inertia"] = {"gain": draw(st.floats(0.5, 5.0)), "lower": 0.1, "upper": 0.5}
    if draw(st.booleans()):
        c.setdefault("adaptation", {}).update(
            {"law": "prediction-error", "beta": draw(st.floats(0.5, 4.0)), "p0": 100.0}
        )
    if draw(st.booleans()):
        c["observer"] = {"bandwidth": draw(st.floats(10.0, 40.0))}
    if draw(st.booleans()):
        c["network_inputs"] = "reference"
        c["coulomb_terms"] = draw(st.integers(0, 3))
    if draw(st.integers(0, 4)) == 0:  # frozen weights run scalar
        c.setdefault("adaptation", {})["frozen"] = True
    return c


@st.composite
def chain_experiments(draw) -> dict:
    """A short two-link chain with a random selection of fields set: every kind it runs is
    batched (``loops.batched_chain``) unless a field the batch does not read is set (friction,
    a rate limit, frozen weights)."""
    link = {"mass": 1.0, "length": 1.0, "com_distance": 0.5, "inertia": 0.1,
            "stiffness": 100.0, "motor_inertia": 0.5}  # fmt: skip
    links = [dict(link), dict(link)]
    if draw(st.booleans()):
        links[1]["mass"] = draw(st.floats(0.5, 1.5))
        links[0]["initial_state"] = [draw(small), 0.0, 0.0, 0.0]
    exp: dict = {
        "plant": {"kind": "chain", "links": links},
        "simulation": {"dt": 1e-3, "duration": 0.3, "steady_state_from": 0.1},
    }
    if draw(st.booleans()):
        exp["reference"] = [
            {"kind": "sine", "amplitude": 0.2, "frequency": 1.0},
            draw(st.sampled_from([
                {"kind": "sine", "amplitude": 0.1, "frequency": 2.0, "offset": 0.1},
                {"kind": "multisine", "terms": [{"amplitude": 0.1, "frequency": 1.0},
                                                {"amplitude": 0.05, "frequency": 3.0}]},
            ])),
        ]  # fmt: skip
    kind = draw(st.sampled_from(["neural", "none", "pd", "model-neural"]))
    c: dict = {"kind": kind}
    if kind == "neural":
        c["gains"] = {"k2": draw(pos)}
        if draw(st.booleans()):
            c["approximator"] = {"kind": "rbf", "nodes": 3}
        if draw(st.integers(0, 4)) == 0:  # frozen weights run scalar
            c["adaptation"] = {"frozen": True}
    elif kind == "model-neural" and draw(st.booleans()):
        c["adaptive_inertia"] = {"gain": draw(st.floats(0.5, 5.0)), "lower": 0.3, "upper": 0.8}
    elif kind == "pd":
        c["kp"] = 10.0
    exp["controller"] = c
    unc: dict = {}
    pick = draw(st.sets(st.sampled_from(["drift", "disturbance", "actuator", "noise",
                                         "per-link", "rate", "friction"]), max_size=2))  # fmt: skip
    if "drift" in pick:
        unc["parameters"] = {"mass": {"drift": {"amplitude": 0.2, "frequency": 2.0}}}
    if "disturbance" in pick:
        unc["disturbances"] = {"link": {"sines": [{"amplitude": 0.5, "frequency": 3.0}]},
                               "motor": {"steps": [{"time": 0.1, "value": 0.2}]}}  # fmt: skip
    if "actuator" in pick:
        unc["actuator"] = {"max_torque": [draw(st.floats(5.0, 30.0)), 20.0]}
    if "rate" in pick:
        unc["actuator"] = {"max_torque": 20.0, "max_rate": 500.0}
    if "noise" in pick:
        unc["noise"] = {"std": [1e-4, 0.0, 1e-4, 0.0], "seed": 3}
    if "per-link" in pick:
        unc["links"] = [
            {},
            {"disturbances": {"link": {"sines": [{"amplitude": 0.3, "frequency": 1.0}]}}},
        ]
    if unc:
        exp["uncertainty"] = unc
    return exp


@st.composite
def experiments(draw) -> dict:
    """A short experiment with a random selection of fields set, batchable or not; a quarter
    of them two-link chains."""
    if draw(st.integers(0, 3)) == 0:
        return draw(chain_experiments())
    exp: dict = {"simulation": {"dt": 1e-3, "duration": 0.3, "steady_state_from": 0.1}}
    if draw(st.booleans()):
        exp["plant"] = {
            k: draw(st.floats(0.5, 2.0)) * v
            for k, v in {"link_inertia": 1.35e-3, "mass": 0.2, "stiffness": 7.47}.items()
            if draw(st.booleans())
        }
        if draw(st.booleans()):
            exp["plant"]["initial_state"] = [draw(small), 0.0, draw(small), 0.0]
    if draw(st.booleans()):
        exp["reference"] = draw(
            st.sampled_from([
                {"kind": "sine", "amplitude": 0.3, "frequency": 2.0, "offset": 0.1},
                {"kind": "multisine", "terms": [{"amplitude": 0.1, "frequency": 1.0},
                                                {"amplitude": 0.05, "frequency": 3.0}]},
            ])
        )  # fmt: skip
    c: dict = {"gains": {f"k{i}": draw(pos) for i in (2, 3, 4) if draw(st.booleans())}}
    if draw(st.booleans()):
        c["approximator"] = draw(
            st.sampled_from([{"kind": "chebyshev", "order": 2}, {"kind": "rbf", "nodes": 3},
                             {"kind": "chebyshev", "order": 4}])
        )  # fmt: skip
    if draw(st.booleans()):
        c["adaptation"] = {"leakage": draw(st.floats(0.01, 0.5)), "eta": draw(st.floats(50, 200))}
    kind = draw(st.sampled_from(["neural", "pd", "model-neural", "exact", "none"]))
    if kind == "pd":  # the PD, batched too
        c = {"kind": "pd", "kd": draw(pos)}
    elif kind in ("exact", "none"):  # the exact-model limit and tau = 0, batched too
        c = {"kind": kind, **({"gains": c["gains"]} if kind == "exact" else {})}
    elif kind == "model-neural":  # batched unless its weights are frozen
        c = {"kind": "model-neural", "gains": c["gains"], **draw(model_neural_fields())}
    exp["controller"] = c
    unc: dict = {}
    pick = draw(st.sets(st.sampled_from(["drift", "step", "disturbance", "noise", "actuator",
                                         "random", "friction"]), max_size=2))  # fmt: skip
    if "drift" in pick:
        unc.setdefault("parameters", {})["stiffness"] = {
            "drift": {"amplitude": draw(st.floats(0.0, 0.3)), "frequency": 2.0}
        }
    if "step" in pick:
        unc.setdefault("parameters", {})["mass"] = {"steps": [{"time": 0.1, "change": 0.5}]}
    if "disturbance" in pick:
        unc["disturbances"] = {"link": {"sines": [{"amplitude": 0.01, "frequency": 3.0}]}}
    if "noise" in pick:
        unc["noise"] = {"std": [1e-4, 0.0, 1e-4, 0.0], "seed": 3}
    if "actuator" in pick:
        unc["actuator"] = {"max_torque": draw(st.floats(0.2, 1.0))}
    if "random" in pick:
        unc["disturbances"] = {"motor": {"random": {"std": 0.01, "seed": 1}}}
    if "friction" in pick:  # the scalar loop only
        unc["friction"] = {"link": {"viscous": 0.001}}
    if unc:
        exp["uncertainty"] = unc
    return exp


def rows(folder: Path) -> list[dict[str, str]]:
    with open(folder / "results.csv", newline="") as fh:
        return list(csv.DictReader(fh))


@settings(max_examples=30, deadline=None, suppress_health_check=list(HealthCheck))
@given(exp=experiments(), k1=st.lists(pos, min_size=2, max_size=3, unique=True))
def test_batched_and_scalar_sweeps_give_the_same_rows(tmp_path_factory, exp, k1) -> None:
    try:
        validate(exp)
    except ExperimentError:
        assume(False)
    folder = tmp_path_factory.mktemp("inclusion")
    src = folder / "e.yaml"
    src.write_text(yaml.safe_dump(exp))
    kind = exp["controller"].get("kind")
    chain = exp.get("plant", {}).get("kind") == "chain"
    swept, scale = {
        "pd": ("controller.kp", 10.0),
        "none": ("plant.links.0.mass" if chain else "plant.mass", 1.0 if chain else 0.2),
    }.get(kind, ("controller.gains.k1", 1.0))
    grid = f"{swept}=" + ",".join(repr(scale * v) for v in k1)
    event("batched loop" if batch_key(validate(exp)) is not None else "scalar loop only")
    event(f"{exp.get('plant', {}).get('kind', 'single-link')} {kind or 'neural'}")
    for out, extra in (("batched", ["--batch", "4"]), ("scalar", ["--batch", "1"])):
        r = runner.invoke(
            app, ["sweep", str(src), "-p", grid, "--out", str(folder / out), "-j", "1", "-q",
                  "--no-plots", *extra],
        )  # fmt: skip
        assert r.exit_code == 0, r.output
    assert rows(folder / "batched") == rows(folder / "scalar")


def test_the_two_neural_kinds_never_share_a_batch() -> None:
    """neural and model-neural with the same network size have different keys."""
    a = batch_key(validate({"controller": {"approximator": {"kind": "chebyshev", "order": 3}}}))
    b = batch_key(validate({"controller": {"kind": "model-neural"}}))
    assert a is not None and b is not None and a != b


def test_inclusion_decides_what_is_batched() -> None:
    assert batch_key(validate({})) is not None
    assert batch_key(validate({"controller": {"adaptation": {"leakage": 0.2}}})) is not None
    drift = {"stiffness": {"drift": {"amplitude": 0.1, "frequency": 1.0}}}
    assert batch_key(validate({"uncertainty": {"parameters": drift}})) is not None
    steps = {"link": {"steps": [{"time": 1.0, "value": 0.1}]}}
    assert batch_key(validate({"uncertainty": {"disturbances": steps}})) is not None
    assert batch_key(validate({"uncertainty": {"actuator": {"max_torque": 0.5}}})) is not None
    assert batch_key(validate({"controller": {"kind": "pd", "kp": 5.0}})) is not None
    assert batch_key(validate({"controller": {"kind": "model-neural"}})) is not None
    inertia = {"kind": "model-neural", "adaptive_inertia": {"gain": 2.0}}
    assert batch_key(validate({"controller": inertia})) is not None
    learning = {"kind": "model-neural", "adaptation": {"law": "prediction-error"},
                "network_inputs": "reference", "observer": {"bandwidth": 20.0}}  # fmt: skip
    assert batch_key(validate({"controller": learning})) is not None
    assert batch_key(validate({"uncertainty": {"noise": {"std": [1e-4, 0, 0, 0]}}})) is not None
    random = {"motor": {"random": {"std": 0.01}}}
    assert batch_key(validate({"uncertainty": {"disturbances": random}})) is not None
    for unread in (
        {"uncertainty": {"actuator": {"max_rate": 5.0}}},
        {"uncertainty": {"friction": {"link": {"viscous": 0.01}}}},
        {"controller": {"kind": "model-neural", "adaptation": {"frozen": True}}},
    ):
        assert batch_key(validate(unread)) is None, unread
    assert batch_key(validate({"controller": {"kind": "exact"}})) is not None
    assert batch_key(validate({"controller": {"kind": "none"}})) is not None


def test_inclusion_decides_what_is_batched_on_a_chain() -> None:
    link = {"mass": 1.0, "length": 1.0, "com_distance": 0.5, "inertia": 0.1, "stiffness": 100.0,
            "motor_inertia": 0.5}  # fmt: skip

    def chain(**fields) -> dict:
        return {"plant": {"kind": "chain", "links": [link, link]}, **fields}

    torques = {"link": {"sines": [{"amplitude": 0.5, "frequency": 3.0}]}}
    drift = {"mass": {"drift": {"amplitude": 0.1, "frequency": 1.0}}}
    friction = {"link": {"viscous": 0.01}}
    for batched in (
        chain(),
        chain(controller={"kind": "none"}),
        chain(controller={"kind": "pd", "kp": 10.0}),
        chain(controller={"approximator": {"kind": "rbf", "nodes": 3}}),
        chain(uncertainty={"disturbances": torques, "actuator": {"max_torque": 10.0}}),
        chain(uncertainty={"parameters": drift}),
        chain(uncertainty={"noise": {"std": [1e-4, 0, 0, 0]}}),
        chain(uncertainty={"links": [{}, {"disturbances": torques, "parameters": drift}]}),
    ):
        key = batch_key(validate(batched))
        assert key is not None and key[0] == "chain", batched
    kinds = ("neural", "none", "pd", "model-neural")
    keys = {batch_key(validate(chain(controller={"kind": k}))) for k in kinds}
    assert len(keys) == len(kinds)
    # the same terms on another link: another structure, another batch
    first = chain(uncertainty={"links": [{"parameters": drift}, {}]})
    second = chain(uncertainty={"links": [{}, {"parameters": drift}]})
    assert batch_key(validate(first)) != batch_key(validate(second))
    assert batch_key(validate(chain(controller={"kind": "model-neural"})))[0] == "chain"
    for unread in (
        chain(controller={"kind": "model-neural", "adaptation": {"frozen": True}}),
        chain(controller={"adaptation": {"frozen": True}}),
        chain(uncertainty={"actuator": {"max_rate": 5.0}}),
        chain(uncertainty={"friction": friction}),
        chain(uncertainty={"links": [{}, {"friction": friction}]}),
    ):
        assert batch_key(validate(unread)) is None, unread
