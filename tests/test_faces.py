"""What users touch beside the numbers: --json, cache hits, provenance, plain YAML from
validate, fjm scenarios, fjm collect, python -m fjm_cli, names that say what a run is."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import yaml
from conftest import PAPER_CNN, short
from typer.testing import CliRunner

from fjm_cli.cli.main import app

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[1]


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def base(tmp: Path, name: str = "paper-cnn", duration: float = 0.5) -> Path:
    p = tmp / f"{name}.yaml"
    p.write_text(yaml.safe_dump({**short(PAPER_CNN, duration, dt=1e-3), "name": name}))
    return p


def test_json_documents_of_run_compare_and_sweep(tmp_path):
    r = invoke("run", base(tmp_path), "--out", tmp_path / "r", "--json")
    doc = json.loads(r.stdout)  # stdout holds the JSON alone
    assert r.exit_code == 0 and doc["folder"] == str(tmp_path / "r") and not doc["cached"]
    assert doc["metrics"]["status"] == "ok" and doc["metrics"]["itae"] > 0
    r = invoke(
        "compare",
        base(tmp_path),
        base(tmp_path, "other"),
        "--out",
        tmp_path / "c",
        "--json",
        "--no-plots",
        "--gate",
        "itae",
    )
    doc = json.loads(r.stdout)  # stdout holds the JSON alone
    assert [row["experiment"] for row in doc["rows"]] == ["paper-cnn", "other"]
    assert doc["gate"]["metrics"] == ["itae"] and doc["gate"]["passed"] is False
    assert r.exit_code == 3
    r = invoke(
        "sweep",
        base(tmp_path),
        "--param",
        "controller.gains.k1=1,2",
        "-j",
        "1",
        "--out",
        tmp_path / "s",
        "--json",
    )
    doc = json.loads(r.stdout)  # stdout holds the JSON alone
    assert r.exit_code == 0 and doc["points"] == 2 and doc["computed"] == 2


def test_an_identical_rerun_is_a_cache_hit_and_force_recomputes(tmp_path):
    exp, out = base(tmp_path), tmp_path / "r"
    assert invoke("run", exp, "--out", out, "-q").exit_code == 0
    before = (out / "trace.h5").stat().st_mtime_ns
    r = invoke("run", exp, "--out", out)
    assert r.exit_code == 0 and "cached" in r.output
    assert (out / "trace.h5").stat().st_mtime_ns == before
    r = invoke("run", exp, "--out", out, "--set", "controller.gains.k1=2.0")
    assert r.exit_code == 2 and "not empty" in r.output  # another experiment: refused
    assert invoke("run", exp, "--out", out, "--force", "-q").exit_code == 0
    assert (out / "trace.h5").stat().st_mtime_ns != before


def test_provenance_in_metrics_config_and_sweep_yaml(tmp_path):
    out = tmp_path / "r"
    assert (
        invoke(
            "run", base(tmp_path), "--out", out, "-q", "--set", "controller.gains.k2=2"
        ).exit_code
        == 0
    )
    prov = json.loads((out / "metrics.json").read_text())["provenance"]
    assert {"fjm_version", "python", "numpy", "numba", "git_describe", "command"} <= set(prov)
    text = (out / "config.yaml").read_text()
    assert "# numba: " in text and yaml.safe_load(text)["controller"]["gains"]["k2"] == 2
    assert (
        invoke(
            "sweep",
            base(tmp_path),
            "--param",
            "controller.gains.k1=1",
            "-j",
            "1",
            "--out",
            tmp_path / "s",
            "-q",
        ).exit_code
        == 0
    )
    assert "numpy" in yaml.safe_load((tmp_path / "s" / "sweep.yaml").read_text())["provenance"]


def test_validate_prints_plain_yaml_whatever_the_width(tmp_path):
    long = "a description " * 20
    f = tmp_path / "e.yaml"
    f.write_text(yaml.safe_dump({**short(PAPER_CNN, 0.5), "description": long}))
    out = subprocess.run(
        [sys.executable, "-m", "fjm_cli", "validate", str(f)],
        capture_output=True,
        text=True,
        check=True,
        env={"COLUMNS": "40", "PATH": ""},
    )
    assert yaml.safe_load(out.stdout)["description"] == long


def test_fjm_scenarios_and_collect(tmp_path):
    sc = ROOT / "configs" / "scenarios"
    r = invoke(
        "scenarios",
        base(tmp_path, duration=12.0),
        base(tmp_path, "other", 12.0),
        "-S",
        sc / "payload.yaml",
        "-S",
        sc / "nominal.yaml",
        "--out",
        tmp_path / "sc",
        "--no-plots",
    )
    assert r.exit_code == 0, r.output
    with open(tmp_path / "sc" / "summary.csv", newline="") as fh:
        got = list(csv.DictReader(fh))
    assert [(g["scenario"], g["experiment"]) for g in got] == [
        ("payload", "paper-cnn"),
        ("payload", "other"),
        ("nominal", "paper-cnn"),
        ("nominal", "other"),
    ]
    assert (
        invoke(
            "sweep",
            base(tmp_path),
            "--param",
            "controller.gains.k1=1,2",
            "-j",
            "1",
            "--out",
            tmp_path / "sw",
            "-q",
        ).exit_code
        == 0
    )
    r = invoke("collect", tmp_path / "sc", tmp_path / "sw", "--out", tmp_path / "all.csv")
    assert r.exit_code == 0, r.output
    with open(tmp_path / "all.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4 + 2
    assert {r["uncertain"] for r in rows if "payload" in r["source"]} == {"True"}
    assert sorted(float(r["k1"]) for r in rows if r["point"]) == [1.0, 2.0]
    r = invoke("collect", tmp_path / "sc", "--out", tmp_path / "all.txt")
    assert r.exit_code == 2 and "csv or .parquet" in r.output


def test_a_run_is_named_after_its_controller(tmp_path):
    out = tmp_path / "r"
    r = invoke(
        "run", base(tmp_path), "--set", "controller.approximator.kind=rbf", "--out", out, "-q"
    )
    assert r.exit_code == 0
    assert yaml.safe_load((out / "config.yaml").read_text())["name"] == "paper-cnn+rbf"


def test_python_dash_m_and_completion():
    out = subprocess.run(
        [sys.executable, "-m", "fjm_cli", "--help"], capture_output=True, text=True, check=True
    )
    assert "tune" in out.stdout and "--install-completion" in out.stdout
