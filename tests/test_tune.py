"""`fjm tune`: a known optimum, kill and resume, best.yaml reproducing its trial, bad input."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from conftest import PAPER_CNN, short
from typer.testing import CliRunner

from fjm_cli.cli.main import app
from fjm_cli.studies.tune import parse_constraint, parse_expression, run_tune

pytest.importorskip("optuna")
runner = CliRunner()
FJM = [sys.executable, "-m", "fjm_cli.cli.main"]


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def base_file(tmp: Path, duration: float = 0.5, **sim) -> Path:
    p = tmp / "base.yaml"
    p.write_text(yaml.safe_dump(short(PAPER_CNN, duration, **sim)))
    return p


def rows(folder: Path) -> list[dict[str, str]]:
    with open(folder / "results.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def quadratic(index: int, values: tuple[float, ...]) -> dict:
    """A test objective with a known optimum: itae = (k1 - 1.3)^2 + 2 (k2 - 2.1)^2 + 0.5."""
    k1, k2 = values
    return {
        "status": "ok",
        "t_end": 1.0,
        "itae": (k1 - 1.3) ** 2 + 2 * (k2 - 2.1) ** 2 + 0.5,
        "max_abs_tau": 0.1,
    }


@pytest.mark.parametrize("sampler", ["tpe", "cmaes"])
def test_the_tuner_finds_a_known_optimum(tmp_path, sampler):
    folder, prog = run_tune(
        base_file(tmp_path),
        ["controller.gains.k1=0.5..3.0", "controller.gains.k2=0.5..3.0"],
        tmp_path / "t",
        "itae",
        trials=80,
        jobs=1,
        seed=3,
        sampler=sampler,
        evaluate=quadratic,
    )
    assert prog.done == 80 and prog.best == pytest.approx(0.5, abs=0.02)
    best = yaml.safe_load((folder / "best.yaml").read_text())
    assert best["controller"]["gains"]["k1"] == pytest.approx(1.3, abs=0.15)
    assert best["controller"]["gains"]["k2"] == pytest.approx(2.1, abs=0.1)
    assert (folder / "convergence.png").is_file() and (folder / "importance.png").is_file()


def test_constraints_keep_infeasible_trials_from_the_best(tmp_path):
    """With 'itae >= 0.9' the optimum lies on the constraint's boundary, not at 0.5."""
    _, prog = run_tune(
        base_file(tmp_path),
        ["controller.gains.k1=0.5..3.0", "controller.gains.k2=0.5..3.0"],
        tmp_path / "t",
        "itae",
        ["itae>=0.9"],
        trials=60,
        jobs=1,
        seed=1,
        evaluate=quadratic,
    )
    assert 0.9 <= prog.best < 1.0


def test_best_yaml_reproduces_its_trial_bit_for_bit(tmp_path):
    out = tmp_path / "t"
    r = invoke(
        "tune",
        base_file(tmp_path),
        "--param",
        "controller.gains.*=1.0..2.5",
        "--objective",
        "itae+0.01*tau_variation",
        "--trials",
        "6",
        "-j",
        "2",
        "--out",
        out,
    )
    assert r.exit_code == 0, r.output
    head = (out / "best.yaml").read_text().splitlines()
    trial = int(head[0].split("(trial ")[1].split(")")[0])
    assert invoke("run", out / "best.yaml", "--out", tmp_path / "run", "-q").exit_code == 0
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    (row,) = [r for r in rows(out) if int(r["point"]) == trial]
    for k in ("itae", "max_ss_error", "tau_variation", "control_energy"):
        assert float(row[k]) == m[k], k
    assert float(head[0].rsplit("= ", 1)[1]) == m["itae"] + 0.01 * m["tau_variation"]
    r = invoke("plot", out)  # the sweep format: fjm plot reads it
    assert r.exit_code == 0 and (out / "sweep_scatter_itae.png").is_file()


def test_a_study_killed_while_making_its_folder_starts_again(tmp_path):
    """Killed right after the folder's manifest: the temporary of its next file, fjm's own
    by its dead writer's pid, is removed and the same command runs."""
    import shutil

    from fjm_cli.io.atomic import write_manifest

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    out = tmp_path / "t"
    out.mkdir()
    write_manifest(out, "tune")
    stale = out / f".sweep.yaml.fjm-{dead.pid}-x1.tmp"
    stale.write_text("half")
    args = ["tune", base_file(tmp_path), "--param", "controller.gains.k1=0.5..3.0", "--trials",
            2, "-j", 1, "-q"]  # fmt: skip
    r = invoke(*args, "--out", out)
    assert r.exit_code == 0, r.output
    assert not stale.exists() and len(rows(out)) == 2
    # killed after the study's manifest (tune.yaml), before the sweep's: it is written again
    again = tmp_path / "again"
    assert invoke(*args, "--out", again).exit_code == 0
    for f in again.iterdir():
        if f.name not in {".fjm.json", ".fjm-lock", "tune.yaml"}:
            shutil.rmtree(f) if f.is_dir() else f.unlink()
    r = invoke(*args, "--out", again)
    assert r.exit_code == 0, r.output
    assert (again / "sweep.yaml").is_file() and len(rows(again)) == 2


def test_kill_and_resume_equals_an_uninterrupted_study(tmp_path):
    base = base_file(tmp_path, 4.0)
    args = [
        *FJM,
        "tune",
        str(base),
        "--param",
        "controller.gains.k1=0.5..3.0",
        "--param",
        "controller.gains.k4=0.5..3.0",
        "--trials",
        "14",
        "-j",
        "1",
        "--seed",
        "5",
        "-q",
    ]
    killed, clean = tmp_path / "killed", tmp_path / "clean"
    proc = subprocess.Popen([*args, "--out", str(killed)], stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if (killed / "results.csv").exists() and len(rows(killed)) >= 5:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert 5 <= len(rows(killed)) < 14, "the kill should land part-way"
    subprocess.run([*args, "--out", str(killed)], check=True)
    subprocess.run([*args, "--out", str(clean)], check=True)
    a, b = rows(killed), rows(clean)
    assert len(a) == len(b) == 14

    def key(rs):
        return sorted((r["controller.gains.k1"], r["controller.gains.k4"], r["itae"]) for r in rs)

    assert key(a) == key(b)  # the same trials, hence the same best value
    best = [yaml.safe_load((f / "best.yaml").read_text()) for f in (killed, clean)]
    assert best[0]["controller"]["gains"] == best[1]["controller"]["gains"]


def test_diverged_trials_are_pruned_never_best(tmp_path):
    """alpha_hat(0) well below 300 diverges within the second (robustness.md)."""
    out = tmp_path / "t"
    r = invoke(
        "tune",
        base_file(tmp_path, 1.0),
        "--param",
        "controller.adaptation.alpha_init=2..600",
        "--trials",
        "8",
        "-j",
        "1",
        "--seed",
        "2",
        "--out",
        out,
    )
    assert r.exit_code == 0, r.output
    got = rows(out)
    assert any(g["status"] == "diverged" for g in got)
    best = yaml.safe_load((out / "best.yaml").read_text())
    ok = [float(g["itae"]) for g in got if g["status"] == "ok"]
    alpha = best["controller"]["adaptation"]["alpha_init"]
    (mine,) = [g for g in got if float(g["controller.adaptation.alpha_init"]) == alpha]
    assert mine["status"] == "ok" and float(mine["itae"]) == min(ok)


@pytest.mark.parametrize(
    "args, words",
    [
        (["--objective", "itea"], "unknown metric itea"),
        (["--objective", "itae+"], "does not parse"),
        (["--objective", "itae**2"], "only metrics"),
        (["--objective", "__import__('os')"], "only metrics"),
        (["--constraint", "max_abs_tau<"], "does not parse"),
        (["--constraint", "max_abs_tau<=itae"], "must be a number"),
        (["--param", "controller.gains.k2=2.0..1.0"], "LO < HI"),
        (["--param", "controller.gains.k2=1,2"], "LO..HI"),
        (["--param", "controller.gainz.k2=1..2"], "controller.gainz"),
        (["--sampler", "grid"], "--sampler"),
        (["--trials", "0"], "--trials"),
    ],
)
def test_bad_input_is_one_line_before_any_trial(tmp_path, args, words):
    params = [] if "--param" in args else ["--param", "controller.gains.k1=1..2"]
    r = invoke("tune", base_file(tmp_path), *params, *args, "--out", tmp_path / "t")
    assert r.exit_code == 2, r.output
    assert words in r.output and len(r.output.strip().splitlines()) == 1, r.output
    assert not (tmp_path / "t").exists()


def test_expressions_evaluate_as_written():
    e = parse_expression("itae + 0.1*tau_variation - max_ss_error/2")
    assert e({"itae": 1.0, "tau_variation": 3.0, "max_ss_error": 0.5}) == pytest.approx(1.05)
    c = parse_constraint("max_abs_tau <= 0.5")
    assert c.violation({"max_abs_tau": 0.4}) < 0 < c.violation({"max_abs_tau": 0.6})


def test_dask_executor_runs_the_trials(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        folder, prog = run_tune(
            base_file(tmp_path),
            ["controller.gains.k1=1.0..2.0"],
            tmp_path / "t",
            "itae",
            trials=3,
            seed=1,
            executor="dask",
            scheduler=cluster.scheduler_address,
        )
    assert prog.done == 3 and len(rows(folder)) == 3 and (folder / "best.yaml").is_file()
