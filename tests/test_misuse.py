"""Misuse, through the command line (issue 11): no wrong result, no lost file, no traceback,
no runaway memory. Each test runs what a user ran."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest
import yaml
from conftest import PAPER_CNN, children, invoke, one_line, short, write
from typer.testing import CliRunner

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[1]
FJM = [sys.executable, "-m", "fjm_cli.cli.main"]
TINY = short(PAPER_CNN, 0.5, dt=1e-3)


def rows(folder: Path) -> list[dict[str, str]]:
    with open(folder / "results.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def wait_until(cond, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(0.05)
    raise AssertionError("timed out")


@pytest.fixture
def base(tmp_path: Path) -> Path:
    return write(tmp_path / "base.yaml", TINY)


@pytest.fixture
def other(tmp_path: Path) -> Path:
    return write(tmp_path / "other.yaml", {**TINY, "name": "other"})


# ------------------------------------------------------------------------------ wrong results
def test_sweep_overlay_point_equals_fjm_run_bit_for_bit(tmp_path, base):
    ov = write(
        tmp_path / "drift.yaml",
        "uncertainty: {parameters: {stiffness: {drift: {amplitude: 0.2, frequency: 7.0}}}}\n",
    )
    spec = "uncertainty.parameters.stiffness.drift.amplitude=0.0,0.3"
    r = invoke(
        "sweep",
        base,
        "--overlay",
        ov,
        "--param",
        spec,
        "-j",
        "1",
        "--out",
        tmp_path / "sw",
        "--no-plots",
        "-q",
    )
    assert r.exit_code == 0, r.output
    got = rows(tmp_path / "sw")
    assert (
        yaml.safe_load((tmp_path / "sw" / "sweep.yaml").read_text())["base"]["uncertainty"][
            "parameters"
        ]["stiffness"]["drift"]["frequency"]
        == 7.0
    )
    for row, amp in zip(got, ("0.0", "0.3"), strict=True):
        out = tmp_path / f"run-{amp}"
        r = invoke(
            "run",
            base,
            "--overlay",
            ov,
            "--set",
            f"uncertainty.parameters.stiffness.drift.amplitude={amp}",
            "--out",
            out,
            "-q",
        )
        assert r.exit_code == 0, r.output
        m = json.loads((out / "metrics.json").read_text())
        for k in ("itae", "ise", "max_ss_error", "control_energy"):
            assert float(row[k]) == m[k], k  # bit for bit (repr round-trips)
    assert got[0]["itae"] != got[1]["itae"]


def test_resume_drops_rows_that_do_not_match_the_spec(tmp_path, base):
    out = tmp_path / "sw"
    spec = ["--param", "controller.gains.k1=1.0,1.5,2.0"]
    assert invoke("sweep", base, *spec, "-j", "1", "--out", out, "-q", "--no-plots").exit_code == 0
    clean = rows(out)
    lines = (out / "results.csv").read_text().splitlines()
    header, body = lines[0], lines[1:]
    bogus = body[0].replace("0,1.0,", "101,1.0,", 1)  # an index outside the spec
    cut = "1,1.5,ok"  # a row cut short
    edited = body[2].replace("2,2.0,", "2,2.5,", 1)  # an edited swept value
    (out / "results.csv").write_text("\n".join([header, body[0], cut, edited, bogus]) + "\n")
    r = invoke("sweep", base, *spec, "-j", "1", "--out", out, "--no-plots")
    assert r.exit_code == 0, r.output
    assert "2 computed, 1 resumed" in r.output and "3 rows of results.csv" in r.output
    assert rows(out) == clean


def test_compare_overlay_hides_the_reported_values(tmp_path):
    cnn, rbf = ROOT / "configs/paper/cnn.yaml", ROOT / "configs/paper/rbf-liu.yaml"
    short_sim = ["--set", "simulation.duration=0.2", "--set", "simulation.steady_state_from=0.1"]
    ov = write(tmp_path / "sat.yaml", "uncertainty: {actuator: {max_torque: 0.05}}\n")
    r = invoke(
        "compare", cnn, rbf, *short_sim, "--overlay", ov, "--out", tmp_path / "c", "--no-plots"
    )
    assert r.exit_code == 0, r.output
    assert "reported values are not shown" in r.output
    header = (tmp_path / "c" / "comparison.csv").read_text().splitlines()[0]
    assert "reported" not in header
    r = invoke("validate", cnn)  # the file as published keeps them
    assert "reported:" in r.output


def test_stability_map_facets_a_third_parameter_and_random_is_a_scatter(tmp_path, base):
    out = tmp_path / "g"
    r = invoke(
        "sweep",
        base,
        "--param",
        "controller.gains.k1=1,2",
        "--param",
        "controller.gains.k2=1,2",
        "--param",
        "controller.adaptation.leakage=0.01,0.1",
        "-j",
        "1",
        "--out",
        out,
    )
    assert r.exit_code == 0, r.output
    from matplotlib.image import imread

    fig = out / "stability_map_itae.png"
    h = imread(fig).shape[0]
    assert h > 1.5 * 4.6 * 150 * 0.9, "two facet rows (one per leakage) expected"
    r = invoke(
        "sweep",
        base,
        "--param",
        "controller.gains.k1=1,2",
        "--param",
        "controller.gains.k2=1,2",
        "--param",
        "controller.gains.k3=" + ",".join(str(1 + i / 10) for i in range(40)),
        "-j",
        "1",
        "--out",
        tmp_path / "m",
    )
    assert r.exit_code == 0 and "no figure" in r.output and "more than 36" in r.output
    r = invoke(
        "sweep",
        base,
        "--random",
        "6",
        "--param",
        "controller.gains.k1=0.5..3",
        "--param",
        "controller.gains.k2=0.5..3",
        "-j",
        "1",
        "--out",
        tmp_path / "r",
    )
    assert r.exit_code == 0, r.output
    assert (tmp_path / "r" / "sweep_scatter_itae.png").is_file()
    assert not (tmp_path / "r" / "stability_map_itae.png").exists()


# ------------------------------------------------------------------------ what the user owns
def test_force_never_deletes_a_folder_fjm_did_not_write(tmp_path, base, other):
    d = tmp_path / "d"
    d.mkdir()
    (d / "thesis.tex").write_text("x")
    for cmd in (["run", base], ["compare", base, other]):
        one_line(invoke(*cmd, "--out", d, "--force"), 2, "not a folder fjm wrote")
    assert (d / "thesis.tex").read_text() == "x"


def test_out_dot_and_root_are_refused_before_simulating(tmp_path, base, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for out in (".", "/", str(tmp_path.parent)):
        one_line(invoke("run", base, "--out", out, "--force"), 2, "refusing")
        one_line(invoke("sweep", base, "--param", "controller.gains.k1=1,2", "--out", out), 2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["base.yaml"]


def _long_run(tmp_path: Path, out: Path, **sim) -> subprocess.Popen:
    exp = write(tmp_path / "long.yaml", short(PAPER_CNN, 600.0, **sim))
    return subprocess.Popen(
        [*FJM, "run", str(exp), "--out", str(out), "-q"], stderr=subprocess.PIPE, text=True
    )


def _staging(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if ".fjm-" in p.name]


def test_sigterm_is_like_ctrl_c_and_stale_staging_is_cleaned(tmp_path):
    out = tmp_path / "r"
    proc = _long_run(tmp_path, out)
    wait_until(lambda: _staging(tmp_path))
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143 and "terminated" in err and "Traceback" not in err, (
        proc.returncode,
        err[-3000:],
    )
    assert not _staging(tmp_path) and not out.exists(), list(tmp_path.iterdir())
    proc = _long_run(tmp_path, out)  # SIGKILL leaves the staging folder behind ...
    wait_until(lambda: _staging(tmp_path))
    proc.kill()
    proc.wait()
    assert _staging(tmp_path)
    short_exp = write(tmp_path / "short.yaml", TINY)
    r = invoke("run", short_exp, "--out", out, "-q")  # ... and the next run removes it
    assert r.exit_code == 0 and not _staging(tmp_path), (r.output, list(tmp_path.iterdir()))


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_workers_exit_when_the_sweep_parent_dies(tmp_path, sig):
    exp = write(tmp_path / "b.yaml", short(PAPER_CNN, 2.0))
    cmd = [
        *FJM,
        "sweep",
        str(exp),
        "-j",
        "2",
        "-q",
        "--no-plots",
        "--out",
        str(tmp_path / "s"),
        "--param",
        "controller.gains.k1=" + ",".join(str(1 + i / 50) for i in range(60)),
    ]
    proc = subprocess.Popen(cmd, stderr=subprocess.DEVNULL)
    wait_until(lambda: (tmp_path / "s" / "results.csv").exists() and len(rows(tmp_path / "s")) >= 2)
    workers = children(proc.pid)
    assert workers, "the pool should have workers"
    proc.send_signal(sig)
    proc.wait(timeout=60)
    wait_until(lambda: not any(alive(w) for w in workers), timeout=15)


def test_a_second_sweep_into_the_same_folder_refuses_at_once(tmp_path):
    exp = write(tmp_path / "b.yaml", short(PAPER_CNN, 20.0))
    spec = ["--param", "controller.gains.k1=" + ",".join(str(1 + i / 50) for i in range(40))]
    out = tmp_path / "s"
    proc = subprocess.Popen(
        [*FJM, "sweep", str(exp), "-j", "1", "-q", "--no-plots", "--out", str(out), *spec],
        stderr=subprocess.DEVNULL,
    )
    try:
        wait_until(lambda: (out / "results.csv").exists() and len(rows(out)) >= 1)
        t0 = time.monotonic()
        r = invoke("sweep", exp, "-j", "1", "--out", out, *spec)
        one_line(r, 2, "another fjm sweep", str(out))
        assert time.monotonic() - t0 < 10
    finally:
        proc.kill()
        proc.wait()


def test_output_respects_the_umask(tmp_path, base):
    old = os.umask(0o022)
    try:
        assert invoke("run", base, "--out", tmp_path / "r", "-q").exit_code == 0
    finally:
        os.umask(old)
    assert (tmp_path / "r").stat().st_mode & 0o777 == 0o755
    for f in ("trace.h5", "metrics.json", "config.yaml"):
        assert (tmp_path / "r" / f).stat().st_mode & 0o777 == 0o644, f


# ------------------------------------------------------------------------- size before spending
def peak_rss_of_run(exp: Path, out: Path, codes: tuple[int, ...] = (0,)) -> int:
    """Peak RSS [bytes] of a fresh process that runs `fjm run EXP --out OUT -q` (through the
    typer app, as the fjm script does) and exits with one of ``codes``."""
    code = (
        "import resource, sys; from fjm_cli.cli.main import app; sys.argv = ['fjm', 'run', "
        f"{str(exp)!r}, '--out', {str(out)!r}, '-q']\n"
        f"try: app()\nexcept SystemExit as e: assert e.code in {codes!r}, e.code\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return int(res.stdout.split()[-1]) * 1024


def test_a_run_streams_its_trace_with_bounded_memory(tmp_path):
    """300,000 recorded rows (96 MB in memory) cost a streamed run no more than 40 MB of RSS
    over a 3,000-row run of the same process."""

    def peak(duration: float) -> int:
        exp = write(tmp_path / f"e{duration}.yaml", short(PAPER_CNN, duration, record_every=1))
        return peak_rss_of_run(exp, tmp_path / str(duration))

    small, big = peak(0.3), peak(30.0)
    with h5py.File(tmp_path / "30.0" / "trace.h5") as f:
        assert f["time"].shape == (300_001,)
    assert big - small < 40 * 2**20, (small, big)


def test_random_signals_are_streamed_with_bounded_memory(tmp_path):
    """3,000,000 steps with noise and a random torque: the per-step signals (144 MB as one
    array) are drawn chunk by chunk, so the run costs under 40 MB over a 30,000-step one."""
    noisy = {
        "noise": {"std": [1e-4, 0, 1e-4, 0], "seed": 1},
        "disturbances": {"motor": {"random": {"std": 0.001, "seed": 2}}},
    }

    def peak(duration: float) -> int:
        exp = write(
            tmp_path / f"n{duration}.yaml",
            {**short(PAPER_CNN, duration, dt=1e-5, record_every=100), "uncertainty": noisy},
        )
        return peak_rss_of_run(exp, tmp_path / f"n{duration}", codes=(0, 1))

    small, big = peak(0.3), peak(30.0)
    assert big - small < 40 * 2**20, (small, big)


def test_a_trace_that_cannot_fit_is_refused_before_running(tmp_path, base, other):
    huge = [
        "--set",
        "simulation.duration=300",
        "--set",
        "simulation.dt=1e-5",
        "--set",
        "simulation.record_every=1",
    ]
    t0 = time.monotonic()
    one_line(invoke("compare", base, other, "--out", tmp_path / "c", *huge), 2, "record_every")
    assert time.monotonic() - t0 < 5 and not (tmp_path / "c").exists()


@pytest.fixture
def tiny_fs(tmp_path):
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    if subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)], capture_output=True
    ).returncode:
        pytest.skip("cannot mount a tmpfs here")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_disk_full_is_one_line_exit_4_and_nothing_half_written(tmp_path, base, tiny_fs):
    exp = write(tmp_path / "e.yaml", short(PAPER_CNN, 3.0))
    one_line(invoke("run", exp, "--out", tiny_fs / "r"), 4, "record_every", "MiB")
    assert list(tiny_fs.iterdir()) == []


def test_disk_full_while_writing_is_caught(tmp_path, tiny_fs, monkeypatch):
    import fjm_cli.io.trace as tr

    monkeypatch.setattr(tr, "free_bytes", lambda folder: 1 << 40)  # the check passes ...
    exp = write(tmp_path / "e.yaml", short(PAPER_CNN, 3.0))
    r = invoke("run", exp, "--out", tiny_fs / "r")  # ... and the disk fills during the write
    one_line(r, 4, "no space left")
    assert list(tiny_fs.iterdir()) == []


def test_sweep_save_traces_on_a_full_disk_gives_error_rows(tmp_path, base, tiny_fs):
    r = invoke(
        "sweep",
        base,
        "--param",
        "controller.gains.k1=1,2",
        "-j",
        "2",
        "--save-traces",
        "--out",
        tiny_fs / "s",
        "--no-plots",
    )
    assert r.exit_code == 0, r.output
    got = rows(tiny_fs / "s")
    assert [g["status"] for g in got] == ["error", "error"] and "free" in got[0]["error"]


def test_write_permission_denied_is_exit_4(tmp_path, base):
    ro = tmp_path / "ro"
    ro.mkdir()
    if subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(ro)], capture_output=True
    ).returncode:
        pytest.skip("cannot mount a read-only tmpfs here")
    try:
        one_line(invoke("run", base, "--out", ro / "r"), 4, "Read-only")
        one_line(invoke("sweep", base, "--param", "controller.gains.k1=1", "--out", ro / "s"), 4)
    finally:
        subprocess.run(["umount", "-l", str(ro)], check=False)


ALIAS_BOMB = "a: &a [x,x,x,x,x,x,x,x,x]\n" + "".join(
    f"{c}: &{c} [{', '.join(['*' + p] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi", strict=True)
)


@pytest.mark.parametrize(
    "text, words",
    [
        (ALIAS_BOMB, ["expands to more than"]),
        ("a: " + "[" * 100_000 + "]" * 100_000 + "\n", ["nested deeper"]),
        ("controller: {gains: {k1: 1:30}}\n", ["base-60"]),
        ("name: a\nname: b\n", ["duplicate key 'name'"]),
        ("name: " + "x" * (1 << 20) + "\n", ["at most"]),
    ],
)
def test_hostile_yaml_is_refused_quickly(tmp_path, text, words):
    f = write(tmp_path / "e.yaml", text)
    t0 = time.monotonic()
    one_line(invoke("validate", f), 2, str(f), *words)
    one_line(invoke("run", f, "--set", "controller.gains.k1=2"), 2)
    assert time.monotonic() - t0 < 5


def test_binary_experiment_and_overlay_name_the_file(tmp_path, base):
    blob = tmp_path / "blob.yaml"
    blob.write_bytes(bytes(range(256)) * 4)
    one_line(invoke("validate", blob), 2, "blob.yaml", "not a text file")
    one_line(invoke("validate", base, "--overlay", blob), 2, "blob.yaml", "not a text file")


def test_grid_size_is_checked_before_expanding(tmp_path, base):
    t0 = time.monotonic()
    one_line(
        invoke(
            "sweep",
            base,
            "--param",
            "controller.gains.k1=0.5:3:1000000000",
            "--out",
            tmp_path / "s",
        ),
        2,
        "1000000",
    )
    one_line(
        invoke(
            "sweep",
            base,
            "--param",
            "controller.gains.k1=0.5:3:2000",
            "--param",
            "controller.gains.k2=0.5:3:2000",
            "--out",
            tmp_path / "s",
        ),
        2,
        "4000000",
    )
    assert time.monotonic() - t0 < 5 and not (tmp_path / "s").exists()


def test_jobs_is_capped_and_checked(tmp_path, base):
    one_line(
        invoke(
            "sweep",
            base,
            "--param",
            "controller.gains.k1=1",
            "--jobs",
            "-1",
            "--out",
            tmp_path / "s",
        ),
        2,
        "--jobs",
    )
    assert not (tmp_path / "s").exists()
    r = invoke(
        "sweep",
        base,
        "--param",
        "controller.gains.k1=1,2",
        "--jobs",
        "1000",
        "--out",
        tmp_path / "s",
        "--no-plots",
    )
    assert r.exit_code == 0 and f"using {os.cpu_count()}" in r.output


# ---------------------------------------------------------------------- one line, exit code
@pytest.fixture
def trace(tmp_path, base) -> Path:
    assert invoke("run", base, "--out", tmp_path / "r", "-q").exit_code == 0
    return tmp_path / "r" / "trace.h5"


@pytest.mark.parametrize("damage", ["truncate", "zero", "flip", "missing", "text"])
def test_plot_on_a_damaged_trace_is_one_line(tmp_path, trace, damage):
    data = trace.read_bytes()
    if damage == "truncate":
        trace.write_bytes(data[: len(data) // 2])
    elif damage == "zero":
        trace.write_bytes(bytes(len(data)))
    elif damage == "flip":
        trace.write_bytes(data[:2000] + bytes(b ^ 0xFF for b in data[2000:6000]) + data[6000:])
    elif damage == "missing":
        with h5py.File(trace, "a") as f:
            del f["e1"]
    else:
        trace.write_text("not a trace\n")
    r = invoke("plot", trace, "--out", tmp_path / "figs")
    assert r.exit_code == 2, r.output
    one_line(r, 2, "trace.h5")


def test_a_corrupt_sweep_yaml_is_one_line(tmp_path, base):
    out = tmp_path / "s"
    spec = ["--param", "controller.gains.k1=1,2"]
    assert invoke("sweep", base, *spec, "-j", "1", "--out", out, "-q").exit_code == 0
    (out / "sweep.yaml").write_text("spec: [unclosed\n")
    one_line(invoke("plot", out), 2, "sweep.yaml")
    one_line(invoke("sweep", base, *spec, "-j", "1", "--out", out), 2, "sweep.yaml")
    (out / "sweep.yaml").write_bytes(b"\x00\xff" * 50)
    one_line(invoke("plot", out), 2, "sweep.yaml")


@pytest.mark.parametrize("bounds", ["0..inf", "-1e400..1", "-1e308..1e308", "nan..1"])
def test_random_with_infinite_bounds(tmp_path, base, bounds):
    r = invoke(
        "sweep",
        base,
        "--random",
        "3",
        "--param",
        f"controller.gains.k1={bounds}",
        "--out",
        tmp_path / "s",
    )
    one_line(r, 2, "--param")
    assert not (tmp_path / "s").exists()


def test_unknown_sweep_metric_is_refused_before_any_point(tmp_path, base):
    one_line(
        invoke(
            "sweep",
            base,
            "--param",
            "controller.gains.k1=1,2",
            "--metric",
            "itea",
            "--out",
            tmp_path / "s",
        ),
        2,
        "itea",
    )
    assert not (tmp_path / "s").exists()


def test_clearer_messages_and_defaults(tmp_path, base):
    f = write(tmp_path / "ref.yaml", "reference: {amplitude: 0.3}\n")
    r = invoke("validate", f)
    assert r.exit_code == 0 and "kind: sine" in r.output and "amplitude: 0.3" in r.output
    ov = write(tmp_path / "rbf.yaml", "controller: {approximator: {kind: rbf, nodes: 3}}\n")
    cheb = write(tmp_path / "cheb.yaml", "controller: {approximator: {kind: chebyshev, order: 4}}")
    r = invoke("validate", cheb, "--overlay", ov)
    assert r.exit_code == 0 and "nodes: 3" in r.output and "order" not in r.output
    one_line(invoke("validate", base, "--overlay", tmp_path), 2, "is a folder")
    one_line(invoke("validate", base, "--overlay", tmp_path / "nope.yaml"), 2, "no such overlay")
