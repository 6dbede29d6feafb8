"""``make ablation``'s study as the Makefile runs it (``python -m fjm_cli.studies.ablation``),
on short runs: every controller as it is and frozen, the anchors, every case, the files."""

from __future__ import annotations

import csv
import shutil
import subprocess
import sys
from pathlib import Path

import yaml

from fjm_cli.studies import ablation

ROOT = Path(__file__).resolve().parents[1]


def short_copy(src: Path, dst: Path) -> Path:
    raw = yaml.safe_load(src.read_text())
    raw["simulation"] = {"dt": 1e-4, "duration": 1.0, "steady_state_from": 0.5,
                         "record_every": 10}  # fmt: skip
    dst.write_text(yaml.safe_dump(raw))
    return dst


def test_the_study_runs_every_controller_frozen_and_every_case(tmp_path):
    scenarios = tmp_path / "scenarios"
    shutil.copytree(ROOT / "configs/scenarios", scenarios)
    for f in scenarios.glob("*.yaml"):  # the events of the 30 s cases within the 1 s runs
        f.write_text(f.read_text().replace("time: 10.0", "time: 0.5"))
    neural = short_copy(ROOT / "configs/learning/cnn.yaml", tmp_path / "cnn.yaml")
    pd = short_copy(ROOT / "configs/baselines/pd.yaml", tmp_path / "pd.yaml")
    out = tmp_path / "out"
    res = subprocess.run(
        [sys.executable, "-m", "fjm_cli.studies.ablation", "--out", str(out), "--scenarios",
         str(scenarios), "--neural", str(neural), "--anchors", str(pd), "--jobs", "1"],
        capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert len(rows) == 3 * len(ablation.CASES)
    assert {r["role"] for r in rows} == {"learning", "frozen", "anchor"}
    assert {r["case"] for r in rows} == {c for c, _ in ablation.CASES}
    frozen = [r for r in rows if r["role"] == "frozen" and r["case"] == "friction"]
    assert float(frozen[0]["link_explained"]) == 0.0  # W = 0: nothing explained
    learning = [r for r in rows if r["role"] == "learning" and r["case"] == "friction"]
    assert float(learning[0]["link_explained"]) > 0.5
    summary = (out / "summary.md").read_text()
    assert "## Targets for learning-cnn" in summary and "learning-cnn (frozen)" in summary
    assert "(max |e1| for t >= 0.5 s)" in summary and "t >= 15" not in summary  # the runs' own
    assert (out / "ablation.png").stat().st_size > 10_000


def test_the_targets_are_computed_not_claimed():
    """A learner no better than its twin fails the ratio targets; one 10x better meets them."""

    def row(name, role, case, err, ex=0.99):
        return {"controller": name, "role": role, "case": case, "status": "ok", "t_end": 1.0,
                "itae": 1.0, "max_ss_error": err, "tau_variation": 1.0, "max_abs_tau": 1.0,
                "link_explained": ex}  # fmt: skip

    for factor, met in ((1.0, False), (10.0, True)):
        rows = []
        for case, _ in ablation.CASES:
            err = 1e-12 if case == "nominal" else 1e-4
            rows += [
                row("l", "learning", case, err),
                row("l (frozen)", "frozen", case, factor * err),
                row("pd", "anchor", case, factor * 1e-4),
            ]
        lines = ablation.targets(rows, "l", "pd")
        ratio_lines = [x for x in lines if "below the frozen twin" in x]
        assert len(ratio_lines) == len(ablation.TARGET_CASES)
        assert all(x.startswith("- met") == met for x in ratio_lines), lines


def test_bad_input_is_one_line_and_exit_2(tmp_path):
    res = subprocess.run(
        [sys.executable, "-m", "fjm_cli.studies.ablation", "--out", str(tmp_path / "o"),
         "--neural", str(tmp_path / "missing.yaml")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1 and "missing.yaml" in res.stderr
    assert not (tmp_path / "o").exists()
