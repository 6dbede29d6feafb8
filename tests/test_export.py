"""`fjm export RUN --format mat|csv` as a user runs it: the files read back to the trace's
values exactly (scipy.io.loadmat, csv), with units, metrics and the experiment."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import yaml
from scipy.io import loadmat
from typer.testing import CliRunner

from fjm_cli.cli.main import app
from fjm_cli.io.trace import read_trace

SHORT = ["--set", "simulation.duration=0.2", "--set", "simulation.steady_state_from=0.0"]


def fjm(*args: str):
    return CliRunner().invoke(app, list(args))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("export")
    single, chain = tmp / "single", tmp / "chain"
    assert fjm("run", "paper/cnn", "--out", str(single), *SHORT).exit_code == 0
    res = fjm("run", "configs/chain/2link-pd.yaml", "--out", str(chain), *SHORT)
    assert res.exit_code == 0, res.output
    return single, chain


def test_mat_reads_back_exactly(runs):
    for run in runs:
        res = fjm("export", str(run), "--format", "mat")
        assert res.exit_code == 0, res.output
        m = loadmat(run / "trace.mat", squeeze_me=False)
        t = read_trace(run / "trace.h5")
        for name, v in t.signals.items():
            got = m[name]
            assert np.array_equal(got.reshape(v.shape), v), name
        assert str(m["units"]["q_l"][0, 0][0]) == "rad"
        assert float(m["metrics"]["itae"][0, 0][0, 0]) == t.metrics["itae"]
        assert yaml.safe_load(str(m["experiment"][0])) == t.experiment
    chain = loadmat(runs[1] / "trace.mat")
    assert chain["q_l"].shape[1] == 2  # time x joint


def test_csv_reads_back_exactly(runs):
    single = runs[0]
    for run in runs:
        out = run / "t.csv"
        res = fjm("export", str(run / "trace.h5"), "--format", "csv", "--out", str(out))
        assert res.exit_code == 0, res.output
        rows = list(csv.reader(out.open()))
        t = read_trace(run / "trace.h5")
        assert rows[0][0] == "time [s]" and len(rows) == len(t["time"]) + 1
        header = rows[0]
        data = np.array(rows[1:], dtype=float)
        col = header.index("q_l [rad]") if run == single else header.index("q_l[1] [rad]")
        expect = t["q_l"] if run == single else t["q_l"][:, 1]
        assert np.array_equal(data[:, col], expect)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["export", "nowhere"], "neither a trace nor a run folder"),
        (["export", "{run}", "--format", "xlsx"], "choose one of mat, csv"),
        (["export", "{run}", "--out", "{run}/x.txt"], "must end in .mat"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(runs, args, message):
    args = [a.replace("{run}", str(runs[0])) for a in args]
    res = fjm(*args)
    assert res.exit_code == 2 and message in res.output
    assert len(res.output.strip().splitlines()) == 1, res.output


def test_a_file_fjm_did_not_write_is_not_replaced(runs, tmp_path):
    mine = tmp_path / "mine.mat"
    mine.write_text("my own")
    res = fjm("export", str(runs[0]), "--out", str(mine))
    assert res.exit_code == 2 and "did not write" in res.output
    assert mine.read_text() == "my own"
    assert fjm("export", str(runs[0]), "--out", str(mine), "--force").exit_code == 0
    assert "q_l" in loadmat(mine)
