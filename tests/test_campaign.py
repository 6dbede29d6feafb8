"""`fjm campaign`: paired Monte Carlo with common random numbers, rates with Wilson intervals,
bootstrap quantiles, paired Wilcoxon tests with Holm's correction; resumable like a sweep."""

from __future__ import annotations

import csv
import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from fjm_cli.cli.main import app
from fjm_cli.studies.stats import Z95, holm, paired, quantile_ci, wilson

SHORT = ["--set", "simulation.duration=1.0", "--set", "simulation.steady_state_from=0.5"]
SPACE = """
name: test-space
description: a payload at 0.2 s and the reference amplitude
overlay:
  uncertainty:
    parameters:
      mass: {steps: [{time: 0.2, change: 0.0}]}
distributions:
  uncertainty.parameters.mass.steps.0.change: uniform(0.0, 0.5)
  reference.amplitude: normal(0.2, 0.03, low=0.15, high=0.25)
"""


def fjm(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture
def space(tmp_path) -> Path:
    p = tmp_path / "space.yaml"
    p.write_text(SPACE)
    return p


def rows(folder: Path) -> list[dict[str, str]]:
    with open(folder / "results.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_a_campaign_of_known_outcome_gives_the_exact_rates(tmp_path, space):
    """No control cannot track a 0.2 rad sine (its error is the reference itself), PD tracks it
    to 1e-3 under these payloads: the rates are 0/n and n/n, with Wilson's closed forms."""
    from fjm_cli.io.config import SHIPPED

    free = yaml.safe_load((SHIPPED / "baselines" / "pd.yaml").read_text())
    free.update(name="free", controller={"kind": "none"})
    (tmp_path / "free.yaml").write_text(yaml.safe_dump(free))
    n = 8
    res = fjm("campaign", "baselines/pd", tmp_path / "free.yaml", "--space", space, "--draws", n,
              "--out", tmp_path / "c", "-j", 1, "--json", *SHORT)  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    per = doc["controllers"]
    pd_name, none_name = "pd", "free"
    assert list(per) == [pd_name, none_name]
    assert per[pd_name]["success"] == n and per[none_name]["success"] == 0
    z2 = Z95**2
    assert per[none_name]["success_ci"] == pytest.approx([0.0, z2 / (n + z2)], abs=1e-12)
    assert per[pd_name]["success_ci"] == pytest.approx([n / (n + z2), 1.0], abs=1e-12)
    assert per[pd_name]["max_ss_error"]["worst"] < 0.01 < per[none_name]["max_ss_error"]["median"]
    (pair,) = doc["pairs"]
    assert pair["max_ss_error"]["win_rate"] == 1.0  # PD lower on every draw
    assert pair["max_ss_error"]["p"] == pytest.approx(2 / 2**n)  # exact: all signs agree
    got = rows(tmp_path / "c")
    assert len(got) == 2 * n and {r["controller"] for r in got} == {pd_name, none_name}
    md = (tmp_path / "c" / "campaign.md").read_text()
    assert f"{n}/{n} (100.0 %)" in md and f"0/{n} (0.0 %)" in md
    assert (tmp_path / "c" / "campaign_ecdf.png").stat().st_size > 10_000
    again = fjm("plot", tmp_path / "c", "--format", "pdf")  # the figures again, from the rows
    assert again.exit_code == 0, again.output
    assert (tmp_path / "c" / "campaign_pairs.pdf").is_file()


def test_common_random_numbers_and_a_draw_rerun_alone(tmp_path, space):
    """Draw i is the same for every controller; draws/NNNN.yaml as an overlay of `fjm run`
    and `--only i` both give that row's metrics to the last bit."""
    out = tmp_path / "c"
    res = fjm("campaign", "baselines/pd", "robust/cnn", "--space", space, "--draws", 3,
              "--out", out, "-j", 1, "--no-plots", "-q", *SHORT)  # fmt: skip
    assert res.exit_code == 0, res.output
    got = rows(out)
    paths = ["uncertainty.parameters.mass.steps.0.change", "reference.amplitude"]
    by = {(r["controller"], r["draw"]): r for r in got}
    for i in range(3):
        assert [by["pd", str(i)][p] for p in paths] == [by["robust-cnn", str(i)][p] for p in paths]
    resolved = []
    for exp in ("baselines/pd", "robust/cnn"):
        r = fjm("validate", exp, "--overlay", out / "draws" / "0002.yaml", *SHORT)
        assert r.exit_code == 0, r.output
        doc = yaml.safe_load(r.stdout)
        resolved.append(doc["uncertainty"])
        assert repr(doc["reference"]["amplitude"]) == by["pd", "2"]["reference.amplitude"]
    assert resolved[0] == resolved[1]
    change = resolved[0]["parameters"]["mass"]["steps"][0]["change"]
    assert repr(change) == by["pd", "2"]["uncertainty.parameters.mass.steps.0.change"]
    run = fjm("run", "robust/cnn", "--overlay", out / "draws" / "0002.yaml", "--out",
              tmp_path / "r", "--json", *SHORT)  # fmt: skip
    assert run.exit_code == 0, run.output
    m = json.loads(run.stdout)["metrics"]
    assert repr(m["max_ss_error"]) == by["robust-cnn", "2"]["max_ss_error"]
    alone = fjm("campaign", "baselines/pd", "robust/cnn", "--space", space, "--only", 2,
                "--json", *SHORT)  # fmt: skip
    assert alone.exit_code == 0, alone.output
    again = json.loads(alone.stdout)["metrics"]
    assert repr(again["robust-cnn"]["itae"]) == by["robust-cnn", "2"]["itae"]
    assert repr(again["pd"]["itae"]) == by["pd", "2"]["itae"]
    assert not (out / "draws" / "extra").exists()


def test_a_campaign_killed_while_making_its_folders_starts_again(tmp_path, space):
    """Killed right after a folder's manifest (the campaign's, or a controller's sweep under
    runs/): the temporary of its next file, fjm's own by its dead writer's pid, is removed and
    the same command runs (CI's floors once refused: "not empty and not a sweep folder")."""
    import shutil

    from fjm_cli.io.atomic import write_manifest

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    args = ["campaign", "paper/cnn", "--space", space, "--draws", 2, "--no-plots", "-q", *SHORT]
    fresh = tmp_path / "fresh"  # killed after the campaign's manifest
    fresh.mkdir()
    write_manifest(fresh, "campaign")
    (fresh / f".campaign.yaml.fjm-{dead.pid}-x1.tmp").write_text("half")
    done = tmp_path / "done"  # killed after a sweep's manifest
    assert fjm(*args, "--out", done).exit_code == 0
    sweep = done / "runs" / "paper-cnn"
    for f in sweep.iterdir():
        if f.name not in {".fjm.json", ".fjm-lock"}:
            shutil.rmtree(f) if f.is_dir() else f.unlink()
    (sweep / f".sweep.yaml.fjm-{dead.pid}-x2.tmp").write_text("half")
    for out in (fresh, done):
        r = fjm(*args, "--out", out)
        assert r.exit_code == 0, r.output
        assert not list(out.rglob(f"*.fjm-{dead.pid}-*.tmp"))
        assert len(rows(out)) == 2


def test_the_same_seed_gives_the_same_rows_with_one_and_two_jobs_and_resumes(tmp_path, space):
    args = ["campaign", "baselines/pd", "paper/cnn", "--space", space, "--draws", 6,
            "--no-plots", "-q", *SHORT]  # fmt: skip
    assert fjm(*args, "--out", tmp_path / "one", "-j", 1).exit_code == 0
    assert fjm(*args, "--out", tmp_path / "two", "-j", 2).exit_code == 0
    one = (tmp_path / "one" / "results.csv").read_text()
    assert one == (tmp_path / "two" / "results.csv").read_text()
    # killed part-way (SIGKILL: no clean-up), then the same command again
    # runs of 3 s leave time to kill it between two rows
    base = [sys.executable, "-m", "fjm_cli.cli.main", *map(str, args), "-j", "1", "--set",
            "simulation.duration=3.0"]  # fmt: skip
    cmd = [*base, "--out", str(tmp_path / "k")]
    full = subprocess.run([*base, "--out", str(tmp_path / "full")], capture_output=True)
    assert full.returncode == 0, full.stderr
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    first = tmp_path / "k" / "runs" / "pd" / "results.csv"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        if first.is_file() and len(first.read_text().splitlines()) >= 3:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (tmp_path / "k" / "results.csv").exists()
    res = subprocess.run([*cmd, "--json"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["resumed"] >= 2 and doc["computed"] + doc["resumed"] == 12
    full_rows = (tmp_path / "full" / "results.csv").read_text()
    assert (tmp_path / "k" / "results.csv").read_text() == full_rows


def test_draws_do_not_depend_on_their_number_and_follow_the_documented_generator(space):
    from scipy.special import ndtr, ndtri

    from fjm_cli.studies.campaign import load_space

    sp = load_space(space)
    u = np.random.default_rng(np.random.SeedSequence(7).spawn(5)[3]).random(2)
    mass, amp = sp.draw(7, 3)
    assert mass == 0.5 * u[0]
    a, b = ndtr(-0.05 / 0.03), ndtr(0.05 / 0.03)
    assert amp == pytest.approx(0.2 + 0.03 * ndtri(a + (b - a) * u[1]), rel=1e-15)
    assert 0.15 <= amp <= 0.25


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("uniform(1, 0)", "lo < hi"),
        ("gauss(0, 1)", "unknown distribution 'gauss'"),
        ("normal(0, -1)", "standard deviation must be > 0"),
        ("choice([])", "non-empty list"),
        ("uniform(0, x)", "must be numbers"),
        ("normal(0.2, 1, lo=0)", "takes no argument 'lo'"),
    ],
)
def test_a_bad_distribution_is_one_line_naming_the_file_and_field(tmp_path, text, words):
    p = tmp_path / "bad.yaml"
    p.write_text(f"distributions:\n  reference.amplitude: '{text}'\n")
    res = fjm("campaign", "baselines/pd", "--space", p, "--draws", 2, "--out", tmp_path / "c")
    assert res.exit_code == 2, res.output
    line = res.output.strip()
    assert "\n" not in line and str(p) in line and "reference.amplitude" in line and words in line
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize(
    ("body", "words"),
    [
        ("distributions:\n  plant.mas: uniform(0, 1)\n", "unknown field plant.mas"),
        ("distributions:\n  plant.initial_state.0: uniform(0, 1)\n", "the whole list"),
        ("distributions:\n  plant.mass: normal(0.2, 1.0)\n", "draw "),
        ("distributions:\n  controller.approximator.order: uniform(1, 4)\n", "whole-number"),
        ("distribution:\n  plant.mass: uniform(0, 1)\n", "unknown field"),
    ],
)
def test_a_bad_space_is_refused_before_anything_runs(tmp_path, body, words):
    p = tmp_path / "bad.yaml"
    p.write_text(body)
    res = fjm("campaign", "paper/cnn", "--space", p, "--draws", 20, "--out", tmp_path / "c")
    assert res.exit_code == 2 and words in res.output, res.output
    assert len(res.output.strip().splitlines()) == 1
    assert not (tmp_path / "c").exists()


# ------------------------------------------------------------------ statistics, synthetic
def test_bootstrap_intervals_cover_the_true_median_about_95_percent_of_the_time():
    """Exponential samples (true median ln 2): the percentile-bootstrap 95 % interval of the
    median holds it in about 95 % of 300 repeats (binomial sd 1.3 %)."""
    rng = np.random.default_rng(11)
    hits = 0
    repeats = 300
    for k in range(repeats):
        x = rng.exponential(size=80)
        _, lo, hi = quantile_ci(x, 0.5, resamples=999, seed=k)
        hits += lo <= math.log(2) <= hi
    assert 0.90 <= hits / repeats <= 0.985, hits


def test_failures_rank_worst_and_the_interval_says_so():
    x = np.r_[np.linspace(1.0, 2.0, 10), [np.inf] * 10]
    est, lo, hi = quantile_ci(x, 0.9)
    assert est == math.inf and hi == math.inf and lo >= 2.0 - 1e-12
    est, _, _ = quantile_ci(x, 0.25)
    assert 1.0 < est < 2.0


def test_wilson_interval_closed_forms_and_symmetry():
    lo, hi = wilson(5, 10)
    assert lo == pytest.approx(1 - hi, abs=1e-15) and lo == pytest.approx(0.2365931, abs=1e-6)
    assert wilson(0, 20)[0] == 0.0 and wilson(20, 20)[1] == 1.0


def test_paired_win_rate_wilcoxon_and_holm():
    a = np.arange(1.0, 11.0)
    r = paired(a, a + 1.0)
    assert r["win_rate"] == 1.0 and r["p"] == pytest.approx(2 / 2**10)
    r = paired(np.r_[a, np.inf], np.r_[a + 1.0, np.inf])  # both failed: a tie, dropped
    assert r["win_rate"] == pytest.approx((10 + 0.5) / 11) and r["p"] == pytest.approx(2 / 2**10)
    r = paired(np.r_[np.inf], np.r_[1.0])
    assert r["win_rate"] == 0.0
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])
