"""Trust, round two (issue 18): nothing the user owns is lost, no stale or wrong result, and
one line with exit 2 or 4 instead of a traceback. Each test runs the command as a user types
it."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import PAPER_CNN, invoke, one_line, short, write
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_misuse import children
from typer.testing import CliRunner

from fjm_cli.io.config import dump_yaml, load_yaml

runner = CliRunner()
FJM = [sys.executable, "-m", "fjm_cli.cli.main"]
TINY = short(PAPER_CNN, 0.2, dt=1e-3)


@pytest.fixture
def tiny(tmp_path: Path) -> Path:
    return write(tmp_path / "tiny.yaml", TINY)


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


# ------------------------------------------------------------------------------- data loss
def test_scenarios_refuse_an_existing_study_without_force(tmp_path: Path, tiny: Path) -> None:
    """Item 1: a second `fjm scenarios --out study` neither replaces study/drift nor the
    user's summary.md; with --force it replaces only what fjm wrote."""
    sc = write(tmp_path / "drift.yaml", {"uncertainty": {"parameters": {"stiffness": {}}}})
    study = tmp_path / "study"
    (study / "drift").mkdir(parents=True)
    (study / "summary.md").write_text("my notes\n")
    r = invoke("scenarios", tiny, "-S", sc, "--out", study, "--no-plots")
    one_line(r, 2, "study", "not empty")
    assert (study / "summary.md").read_text() == "my notes\n"
    r = invoke("scenarios", tiny, "-S", sc, "--out", study, "--no-plots", "--force")
    one_line(r, 2, "not a folder fjm wrote")
    assert (study / "summary.md").read_text() == "my notes\n"
    fresh = tmp_path / "fresh"
    assert invoke("scenarios", tiny, "-S", sc, "--out", fresh, "--no-plots").exit_code == 0
    assert (fresh / "drift" / "comparison.csv").is_file()
    one_line(invoke("scenarios", tiny, "-S", sc, "--out", fresh, "--no-plots"), 2, "--force")
    r = invoke("scenarios", tiny, "-S", sc, "--out", fresh, "--no-plots", "--force")
    assert r.exit_code == 0, r.output
    (fresh / "mine.txt").write_text("keep")
    r = invoke("scenarios", tiny, "-S", sc, "--out", fresh, "--no-plots", "--force")
    one_line(r, 2, "mine.txt", "did not write")
    assert (fresh / "mine.txt").read_text() == "keep"


def test_scenarios_refuse_two_scenarios_of_one_name_before_running(
    tmp_path: Path, tiny: Path
) -> None:
    """Item 6 and a missing overlay: checked before anything is written."""
    a = write(tmp_path / "drift.yaml", {"uncertainty": {}})
    (tmp_path / "other").mkdir()
    b = write(tmp_path / "other" / "drift.yaml", {"uncertainty": {}})
    out = tmp_path / "study"
    one_line(invoke("scenarios", tiny, "-S", a, "-S", b, "--out", out), 2, "drift", "rename")
    one_line(invoke("scenarios", tiny, "-S", a, "-S", tmp_path / "gone.yaml", "--out", out), 2)
    assert not out.exists()


def test_collect_never_overwrites_what_it_did_not_write(tmp_path: Path, tiny: Path) -> None:
    """Item 2: an existing file is replaced only if collect wrote it, or with --force; a
    sweep's results.csv never."""
    run = tmp_path / "run"
    assert invoke("run", tiny, "--out", run, "-q").exit_code == 0
    mine = write(tmp_path / "mine.csv", "my,data\n1,2\n")
    one_line(invoke("collect", run, "--out", mine), 2, "mine.csv", "--force")
    assert mine.read_text() == "my,data\n1,2\n"
    table = tmp_path / "table.csv"
    assert invoke("collect", run, "--out", table).exit_code == 0
    assert invoke("collect", run, "--out", table).exit_code == 0  # its own table: replaced
    assert len(rows(table)) == 1
    assert invoke("collect", run, "--out", mine, "--force").exit_code == 0
    assert rows(mine)[0]["name"] == "paper-cnn"
    sweep = tmp_path / "sweep"
    r = invoke("sweep", tiny, "-p", "controller.gains.k1=1,2", "--out", sweep, "-j", "1", "-q")
    assert r.exit_code == 0, r.output
    before = (sweep / "results.csv").read_bytes()
    for extra in ([], ["--force"]):
        r = invoke("collect", run, "--out", sweep / "results.csv", *extra)
        one_line(r, 2, "results.csv")
    assert (sweep / "results.csv").read_bytes() == before


def test_force_keeps_files_the_user_added(tmp_path: Path, tiny: Path) -> None:
    """Item 3: --force replaces fjm's files only; a user's notes.txt and myplots/ are kept
    (the command is refused with one line)."""
    run = tmp_path / "run"
    assert invoke("run", tiny, "--out", run, "-q").exit_code == 0
    (run / "notes.txt").write_text("mine")
    (run / "myplots").mkdir()
    (run / "myplots" / "a.png").write_bytes(b"png")
    one_line(invoke("run", tiny, "--out", run, "--force"), 2, "notes.txt", "myplots/")
    assert (run / "notes.txt").read_text() == "mine"
    assert (run / "myplots" / "a.png").read_bytes() == b"png"
    (run / "notes.txt").unlink()
    (run / "myplots" / "a.png").unlink()
    (run / "myplots").rmdir()
    assert invoke("run", tiny, "--out", run, "--force", "-q").exit_code == 0


def test_force_through_a_symlink_leaves_nothing_behind(tmp_path: Path, tiny: Path) -> None:
    real, link = tmp_path / "real", tmp_path / "link"
    assert invoke("run", tiny, "--out", real, "-q").exit_code == 0
    link.symlink_to(real)
    assert invoke("run", tiny, "--out", link, "--force", "-q").exit_code == 0
    assert link.is_symlink() and (link / "trace.h5").is_file()
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_plot_never_replaces_a_users_file(tmp_path: Path, tiny: Path) -> None:
    """Item 5: a figure whose name a user's file has is refused (nothing written) unless
    --force; figures fjm drew are replaced freely, and recorded in the run's manifest."""
    run = tmp_path / "run"
    assert invoke("run", tiny, "--out", run, "-q").exit_code == 0
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "torque.png").write_bytes(b"my figure")
    one_line(invoke("plot", run, "--out", mine), 2, "torque.png", "--force")
    assert sorted(p.name for p in mine.iterdir()) == ["torque.png"]
    assert (mine / "torque.png").read_bytes() == b"my figure"
    assert invoke("plot", run, "--out", mine, "--force", "-q").exit_code == 0
    assert (mine / "torque.png").read_bytes() != b"my figure"
    assert invoke("plot", run, "-q").exit_code == 0  # into the run folder: fjm's own
    assert invoke("plot", run, "-q").exit_code == 0  # again: its own figures are replaced
    assert invoke("run", tiny, "--out", run, "--force", "-q").exit_code == 0


def test_two_runs_into_one_folder_do_not_race(tmp_path: Path, tiny: Path) -> None:
    """Item 4: a second `fjm run --out race` while the first is writing is refused at once,
    and the first still finishes. The first is paused (SIGSTOP) while it holds the folder's
    lock, so the two overlap whatever the machine's speed; started side by side they may
    not (the later one then finds the finished run, a cache hit, exit 0)."""
    import signal

    out = tmp_path / "race"
    lock = tmp_path / ".race.fjm-lock"
    env = {**os.environ, "CI": "true"}
    cmd = [*FJM, "run", str(tiny), "--out", str(out), "-q", "--set", "simulation.duration=30",
           "--set", "simulation.steady_state_from=1"]  # fmt: skip
    first = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env=env)  # fmt: skip
    try:
        deadline = time.monotonic() + 300
        while not lock.exists() and first.poll() is None and time.monotonic() < deadline:
            time.sleep(0.001)
        first.send_signal(signal.SIGSTOP)
        assert lock.exists(), "the first run never held the folder's lock"
        second = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
        assert second.returncode == 2, second.stderr
        assert "another fjm command is writing" in second.stderr, second.stderr
        assert len(second.stderr.strip().splitlines()) == 1, second.stderr
    finally:
        first.send_signal(signal.SIGCONT)
    assert first.wait(timeout=300) == 0, first.stderr.read() if first.stderr else ""
    assert (out / "trace.h5").is_file() and not lock.exists()


def _tune(folder: Path, tiny: Path, *extra: str):
    return invoke(
        "tune", tiny, "-p", "controller.gains.k1=0.5..3", "--objective", "itae",
        "--trials", "2", "--seed", "0", "-j", "1", "--out", folder, "-q", *extra,
    )  # fmt: skip


def test_a_study_without_its_database_is_refused(tmp_path: Path, tiny: Path) -> None:
    """Items 7 and 15: a deleted, emptied or damaged study.db never starts a new study over
    the old rows."""
    pytest.importorskip("optuna")
    out = tmp_path / "tune"
    r = _tune(out, tiny)
    assert r.exit_code == 0, r.output
    before = (out / "results.csv").read_bytes()
    db = out / "study.db"
    saved = db.read_bytes()
    db.write_bytes(b"")
    one_line(_tune(out, tiny), 2, "study.db", "empty")
    db.unlink()
    one_line(_tune(out, tiny), 2, "study.db", "missing")
    db.write_bytes(b"this is not sqlite" * 100)
    one_line(_tune(out, tiny), 2, "study.db", "not an SQLite")
    db.write_bytes(b"SQLite format 3\x00" + b"\x01" * 4000)
    one_line(_tune(out, tiny), 2, "study.db")
    assert (out / "results.csv").read_bytes() == before
    db.write_bytes(saved)
    assert _tune(out, tiny).exit_code == 0


# ----------------------------------------------------------------------- wrong or stale
@pytest.mark.parametrize("command", ["sweep", "tune"])
def test_overlapping_params_are_refused(tmp_path: Path, tiny: Path, command: str) -> None:
    """Item 8: two --param that set the same field."""
    grid = ("controller.gains.k1=1,2", "controller.gains.*=3,4")
    if command == "tune":
        grid = ("controller.gains.k1=1..2", "controller.gains.*=3..4")
        pytest.importorskip("optuna")
    extra = ["--objective", "itae"] if command == "tune" else []
    r = invoke(command, tiny, "-p", grid[0], "-p", grid[1], "--out", tmp_path / "o", *extra)
    one_line(r, 2, "controller.gains.k1", "one --param")
    r = invoke(command, tiny, "-p", grid[1].replace("*", "k2+controller.gains.k2"),
               "--out", tmp_path / "o", *extra)  # fmt: skip
    one_line(r, 2, "twice")
    assert not (tmp_path / "o").exists()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(max_size=40))
def test_any_text_reads_back_the_same(text: str) -> None:
    """Item 9 (property): every string fjm writes into YAML reads back as that string."""
    doc = {"name": text, "description": text, "list": [text], text or "k": 1.5}
    assert load_yaml(dump_yaml(doc)) == doc


NAME_CHARS = "abcdefxyzEIO0123456789_.+-"


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow,
          HealthCheck.function_scoped_fixture])  # fmt: skip
@given(
    name=st.text(NAME_CHARS, min_size=1, max_size=12).filter(lambda s: s not in {".", ".."}),
    description=st.text(max_size=30),
)
def test_names_round_trip_through_the_files_fjm_writes(
    tmp_path_factory, name: str, description: str
) -> None:
    """Item 9: a run with any valid name and description (1e5, 0o17, a newline) writes a
    config.yaml that validates, and the same run again is a cache hit."""
    folder = tmp_path_factory.mktemp("names")
    exp = {**TINY, "name": name, "description": description}
    src = folder / "e.yaml"
    src.write_text(dump_yaml(exp))
    out = folder / "run"
    r = invoke("run", src, "--out", out, "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["cached"] is False
    config = out / "config.yaml"
    assert invoke("validate", config).exit_code == 0
    assert load_yaml(config.read_text())["name"] == name
    assert load_yaml(config.read_text())["description"] == description
    again = invoke("run", src, "--out", out, "--json")
    assert again.exit_code == 0 and json.loads(again.stdout)["cached"] is True


def test_a_newline_in_an_argument_stays_in_its_comment(tmp_path: Path, tiny: Path) -> None:
    out = tmp_path / "run"
    r = subprocess.run(
        [*FJM, "run", str(tiny), "--out", str(out), "-q", "--set", 'description="a\nname: evil"'],
        capture_output=True, text=True, env={**os.environ, "CI": "true"},
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    text = (out / "config.yaml").read_text()
    assert not any(line.startswith("name: evil") for line in text.splitlines()), text
    assert "# command: " in text and "\\n" in text  # the newline escaped in its comment
    assert load_yaml(text)["description"] == "a name: evil"  # YAML folds the quoted newline
    assert load_yaml(text)["name"] == "paper-cnn"


@pytest.mark.parametrize("damage", ["truncate", "empty", "flip"])
def test_a_damaged_trace_is_no_cache_hit(tmp_path: Path, tiny: Path, damage: str) -> None:
    """Item 10: the cache checks the size and checksum of every file it wrote."""
    out = tmp_path / "run"
    assert invoke("run", tiny, "--out", out, "-q").exit_code == 0
    trace = out / "trace.h5"
    data = trace.read_bytes()
    if damage == "truncate":
        trace.write_bytes(data[: len(data) // 2])
    elif damage == "empty":
        trace.write_bytes(b"")
    else:
        trace.write_bytes(data[:-100] + bytes(b ^ 0xFF for b in data[-100:]))
    r = invoke("run", tiny, "--out", out, "--json")
    assert r.exit_code == 2 and "cached" not in r.output  # not a hit; not replaced silently
    r = invoke("run", tiny, "--out", out, "--json", "--force")
    assert r.exit_code == 0 and json.loads(r.stdout)["cached"] is False
    assert json.loads(invoke("run", tiny, "--out", out, "--json").stdout)["cached"] is True


def test_json_is_always_valid_json(tmp_path: Path) -> None:
    """Item 11: an infinite metric is written as null with a reason, in --json and in
    metrics.json (strict parsers refuse Infinity)."""
    from fjm_cli.io.atomic import json_text

    doc = {"metrics": {"itae": float("inf"), "iae": float("nan"), "rmse": 1.0}}
    text = json_text(doc)
    parsed = json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert parsed["metrics"] == {"itae": None, "iae": None, "rmse": 1.0}
    assert parsed["non_finite"] == ["metrics.itae (inf)", "metrics.iae (nan)"]
    exp = write(tmp_path / "big.yaml", {**TINY, "controller": {"kind": "pd", "kp": 1e300}})
    r = invoke("run", exp, "--out", tmp_path / "r", "--json")
    doc = json.loads(r.stdout, parse_constant=lambda c: pytest.fail(f"{c} in --json"))
    on_disk = (tmp_path / "r" / "metrics.json").read_text()
    json.loads(on_disk, parse_constant=lambda c: pytest.fail(f"{c} in metrics.json"))
    assert r.exit_code in (0, 1) and doc["metrics"]["status"] in {"ok", "diverged"}


def test_integer_fields_sweep_over_integers(tmp_path: Path, tiny: Path) -> None:
    """Item 12: order=1:4:4 sweeps 1, 2, 3, 4 (not error rows); 1:4:3 (2.5) is refused
    before any point runs; tune draws whole numbers."""
    out = tmp_path / "s"
    r = invoke("sweep", tiny, "-p", "controller.approximator.order=1:4:4", "--out", out, "-q",
               "-j", "1")  # fmt: skip
    assert r.exit_code == 0, r.output
    got = rows(out / "results.csv")
    assert [g["controller.approximator.order"] for g in got] == ["1", "2", "3", "4"]
    assert all(g["status"] == "ok" for g in got), got
    r = invoke("sweep", tiny, "-p", "controller.approximator.order=1:4:3", "--out",
               tmp_path / "t")  # fmt: skip
    one_line(r, 2, "whole number")
    one_line(invoke("sweep", tiny, "-p", "controller.approximator.order=1,2.5",
                    "--out", tmp_path / "t"), 2, "whole number")  # fmt: skip
    assert not (tmp_path / "t").exists()
    pytest.importorskip("optuna")
    tune = tmp_path / "tune"
    r = invoke("tune", tiny, "-p", "controller.approximator.order=1..5", "--objective", "itae",
               "--trials", "3", "-j", "1", "--out", tune, "-q")  # fmt: skip
    assert r.exit_code == 0, r.output
    got = rows(tune / "results.csv")
    assert got and all(g["status"] == "ok" for g in got), got
    assert all(g["controller.approximator.order"] in list("12345") for g in got)


# ----------------------------------------------------------------------- no tracebacks
@pytest.mark.parametrize(
    "objective", ["itae/0", "itae/(iae-iae)", "1e999*itae", "itae" + "+itae" * 3000, "x" * 100_000]
)
def test_objectives_never_crash_a_study(tmp_path: Path, tiny: Path, objective: str) -> None:
    """Items 13 and 22: a zero denominator gives a trial without a value; a huge expression
    is refused."""
    pytest.importorskip("optuna")
    out = tmp_path / "t"
    r = invoke("tune", tiny, "-p", "controller.gains.k1=1..2", "--objective", objective,
               "--trials", "2", "-j", "1", "--out", out, "-q")  # fmt: skip
    if "/" in objective:
        assert r.exit_code == 0, r.output
        assert len(rows(out / "results.csv")) == 2
        again = invoke("tune", tiny, "-p", "controller.gains.k1=1..2", "--objective",
                       objective, "--trials", "3", "-j", "1", "--out", out, "-q")  # fmt: skip
        assert again.exit_code == 0, again.output
    else:
        one_line(r, 2, "--objective")


def test_a_negative_constraint_bound_is_a_bound(tmp_path: Path, tiny: Path) -> None:
    from fjm_cli.studies.tune import parse_constraint

    c = parse_constraint("itae<=-1")
    assert c.bound == -1.0 and c.violation({"itae": 0.5}) == 1.5


@pytest.mark.parametrize(
    "override",
    [
        "simulation.dt=5e-324",
        "simulation.duration=1e308",
        "simulation.record_every=100000000000000000000000",
        "controller.kind=[1]",
        "plant.links.².mass=1",
        "description=!!timestamp foo",
        "description=!!float abc",
        "uncertainty.noise={std: [0, 0, 0, 0], seed: 99999999999999999999999}",
    ],
)
def test_bad_values_are_one_line(tiny: Path, override: str) -> None:
    """Items 14, 17, 21 and the smaller ones."""
    r = invoke("run", tiny, "--set", override, "--out", "nowhere")
    one_line(r, 2)
    assert not Path("nowhere").exists()


def test_a_list_reference_then_a_field_of_its_item(tmp_path: Path, tiny: Path) -> None:
    r = invoke("run", tiny, "--set", "reference=[1]", "--set", "reference.0.offset=1")
    one_line(r, 2, "reference")


@pytest.mark.parametrize("value", ["plant.initial_state=[0,0,0,0]", "uncertainty.actuator=="])
def test_yaml_errors_in_sweep_values(tmp_path: Path, tiny: Path, value: str) -> None:
    """Item 18."""
    one_line(invoke("sweep", tiny, "-p", value, "--out", tmp_path / "s"), 2, "--param")


@pytest.mark.parametrize(
    ("metrics", "config"),
    [
        ("[1, 2]", "name: a"),
        ('"text"', "name: a"),
        ("{not json", "name: a"),
        ('{"status": "ok"}', "- a\n- b"),
        ('{"status": "ok"}', "name: [unclosed"),
        ('{"status": "ok"}', "description: !!timestamp foo"),
        ('{"status": "ok"}', "name: !!python/object:os.system x"),
    ],
)
def test_collect_skips_a_damaged_folder(tmp_path: Path, tiny: Path, metrics, config) -> None:
    """Items 19 and 20: one bad folder is skipped with one warning; collect and the cache go
    on."""
    good = tmp_path / "all" / "good"
    assert invoke("run", tiny, "--out", good, "-q").exit_code == 0
    bad = tmp_path / "all" / "bad"
    bad.mkdir()
    (bad / "metrics.json").write_text(metrics)
    (bad / "config.yaml").write_text(config)
    table = tmp_path / "t.csv"
    r = invoke("collect", tmp_path / "all", "--out", table)
    assert r.exit_code == 0, r.output
    assert "warning: skipped" in r.output and str(bad) in r.output
    assert [row["name"] for row in rows(table)] == ["paper-cnn"]
    # the cache check on the same damage: no hit, no crash
    (good / "metrics.json").write_text(metrics)
    (good / "config.yaml").write_text(config)
    r = invoke("run", tiny, "--out", good)
    one_line(r, 2, "not empty")


def test_collect_skips_foreign_result_columns(tmp_path: Path, tiny: Path) -> None:
    sweep = tmp_path / "all" / "s"
    r = invoke("sweep", tiny, "-p", "controller.gains.k1=1,2", "--out", sweep, "-j", "1", "-q")
    assert r.exit_code == 0
    (sweep / "results.csv").write_text("a,b\n1,2\n")
    r = invoke("collect", tmp_path / "all", "--out", tmp_path / "t.csv")
    assert r.exit_code == 0 and "warning: skipped" in r.output, r.output


def test_collect_and_plot_usage_errors_exit_2(tmp_path: Path) -> None:
    one_line(invoke("collect", tmp_path / "nonexistent"), 2, "no such folder")
    f = tmp_path / "file"
    f.write_text("x")
    one_line(invoke("plot", tmp_path, "--out", f), 2, "not a folder")


@pytest.mark.parametrize("kind", ["dev", "fifo", "big"])
def test_validate_reads_only_regular_small_files(tmp_path: Path, kind: str) -> None:
    """Item 23: /dev/zero and a FIFO are refused at once; a big file after limit + 1 bytes."""
    if kind == "dev":
        path = Path("/dev/zero")
    elif kind == "fifo":
        path = tmp_path / "fifo"
        os.mkfifo(path)
    else:
        path = tmp_path / "big.yaml"
        path.write_text("# " + "x" * (1 << 21))
    start = time.monotonic()
    r = invoke("validate", path)
    one_line(r, 2, str(path))
    assert time.monotonic() - start < 60  # it returned at all: no endless read, no hang


def test_usage_errors_are_one_line() -> None:
    one_line(invoke("run", "--bogus"), 2, "fjm run", "--bogus")
    one_line(invoke("run"), 2, "Missing argument")
    one_line(invoke("sweep", "x.yaml", "--jobs", "many"), 2, "--jobs")


def test_validation_errors_say_the_field_on_the_first_line(tmp_path: Path) -> None:
    bad = write(tmp_path / "bad.yaml", {"controller": {"gains": {"k1": -1}}, "plant": {"x": 1}})
    r = invoke("validate", bad)
    assert r.exit_code == 2
    first = r.output.strip().splitlines()[0]
    assert "bad.yaml" in first and ("controller.gains.k1" in first or "plant.x" in first), first


def test_a_sweep_killed_while_making_its_folder_starts_again(tmp_path: Path, tiny: Path) -> None:
    """A kill between the folder's manifest and its spec (CI's floors once, inside a
    campaign) leaves the temporary of either: fjm's own, named with the dead writer's pid.
    The same command again removes it and runs; a live writer's temporary, or a file of the
    user's, still make fjm refuse the folder."""
    from fjm_cli.io.atomic import MANIFEST, write_manifest

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    args = [*FJM, "sweep", str(tiny), "-p", "controller.gains.k1=1:2:2", "-q"]
    for i, leftover in enumerate([f".{MANIFEST}", ".sweep.yaml"]):
        out = tmp_path / f"s{i}"
        out.mkdir()
        (out / ".fjm-lock").touch()
        if leftover == ".sweep.yaml":
            write_manifest(out, "sweep")  # as the killed sweep had
        stale = out / f"{leftover}.fjm-{dead.pid}-abc123.tmp"
        stale.write_text("half")
        r = subprocess.run([*args, "--out", str(out)], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        assert not stale.exists() and len(rows(out / "results.csv")) == 2
    for i, other in enumerate([f".sweep.yaml.fjm-{os.getpid()}-abc123.tmp", "notes.txt"]):
        out = tmp_path / f"t{i}"
        out.mkdir()
        (out / other).write_text("mine")
        r = subprocess.run([*args, "--out", str(out)], capture_output=True, text=True)
        assert r.returncode == 2 and "not empty and not a sweep folder" in r.stderr, r.stderr
        assert (out / other).read_text() == "mine"


def test_a_killed_worker_does_not_take_the_sweep_down(tmp_path: Path, tiny: Path) -> None:
    """Item 16: kill -9 of a pool worker: the sweep restarts the pool, runs the lost points
    again and finishes with every row. Points of 400,000 steps, so that the sweep still runs
    when its first row is written (of 4,000 steps, CI's floors once finished all 16 between two
    looks for a worker)."""
    out = tmp_path / "s"
    proc = subprocess.Popen(
        [*FJM, "sweep", str(tiny), "-p", "controller.gains.k1=0.5:3:16", "--out", str(out),
         "-j", "2", "--batch", "1", "--set", "simulation.duration=40",
         "--set", "simulation.dt=1e-4", "--set", "simulation.steady_state_from=1"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "CI": "true", "PYTHONFAULTHANDLER": "1"},
    )  # fmt: skip
    killed = False
    deadline = time.monotonic() + 120
    while not killed and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
        done = len(rows(out / "results.csv")) if (out / "results.csv").exists() else 0
        kids = _children(proc.pid)
        if done >= 1 and kids:
            os.kill(kids[-1], 9)
            killed = True
    try:
        _, err = proc.communicate(timeout=300)
    except subprocess.TimeoutExpired:  # say where it hangs: faulthandler prints every thread
        os.kill(proc.pid, signal.SIGABRT)
        _, err = proc.communicate(timeout=60)
        pytest.fail(f"the sweep hung after its worker was killed:\n{err[-8000:]}")
    assert killed, "no worker to kill"
    assert proc.returncode == 0, err
    got = rows(out / "results.csv")
    assert sorted(int(g["point"]) for g in got) == list(range(16)), got
    assert "Traceback" not in err


def test_the_end_of_a_sweep_does_not_wait_for_a_worker_that_never_exits(monkeypatch) -> None:
    """The pool's shutdown after the last unit: a worker that does not end (here a thread
    that keeps it alive; in CI once, after its sibling's kill -9) is killed after the grace
    period instead of hanging the sweep in the executor's join."""
    import threading

    from fjm_cli.studies import sweep

    monkeypatch.setattr(sweep, "SHUTDOWN_GRACE", 2.0)
    pool = sweep.RestartingPool(1)
    code = "import threading, time; threading.Thread(target=time.sleep, args=(3600,)).start()"
    assert pool.submit(exec, code).result(timeout=120) is None
    procs = list(pool.pool._processes.values())
    ender = threading.Thread(target=pool.shutdown, daemon=True)
    t0 = time.monotonic()
    ender.start()
    ender.join(timeout=120)
    assert not ender.is_alive(), "the shutdown hung"
    assert time.monotonic() - t0 >= 2.0  # it did wait for the worker first
    for p in procs:
        p.join(timeout=10)
        assert p.exitcode is not None, "the worker is still alive"


def _children(pid: int) -> list[int]:
    """The pool's worker processes of ``pid`` (spawned ones; not its resource tracker)."""
    workers = []
    for c in children(pid):
        try:
            cmd = Path(f"/proc/{c}/cmdline").read_bytes()
        except OSError:
            continue
        if b"spawn_main" in cmd:
            workers.append(c)
    return workers


def test_brackets_in_messages_are_printed_as_they_are(tmp_path: Path) -> None:
    """rich markup never eats text: a path with [tune] in it is printed whole."""
    one_line(invoke("collect", tmp_path / "runs[tune]"), 2, "runs[tune]: no such folder")
    one_line(invoke("run", tmp_path / "[bold]x.yaml"), 2, "[bold]x.yaml")


def test_provenance_never_records_a_users_commit_as_fjms(tmp_path: Path) -> None:
    """fjm's package inside a user's git repository (a venv in their project) records no
    git_describe; in fjm's own checkout it records fjm's."""
    import shutil

    from fjm_cli.io import provenance

    repo = tmp_path / "user-project"
    shutil.copytree(
        Path(provenance.__file__).parent.parent, repo / "lib" / "fjm_cli",
        ignore=shutil.ignore_patterns("__pycache__", "configs"),
    )  # fmt: skip
    (repo / "lib" / "pyproject.toml").write_text('[project]\nname = "their-app"\n')
    git = ["git", "-c", "user.name=u", "-c", "user.email=u@x"]
    subprocess.run([*git, "init", "-q", str(repo)], check=True)
    subprocess.run([*git, "-C", str(repo), "add", "-A"], check=True)
    subprocess.run([*git, "-C", str(repo), "commit", "-qm", "theirs"], check=True)
    code = "from fjm_cli.io.provenance import git_describe; print(repr(git_describe()))"
    out = subprocess.run(
        [sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": str(repo / "lib")},
        capture_output=True, text=True, check=True, cwd=tmp_path,
    )  # fmt: skip
    assert out.stdout.strip() == "None", out.stdout


def test_importing_the_figures_keeps_the_callers_backend() -> None:
    """A notebook's inline backend stays on after fjm's figures are imported (issue 22)."""
    code = (
        "import matplotlib; matplotlib.use('svg');"
        " import fjm_cli.viz.plotting, fjm_cli.viz.sweep_plots;"
        " print(matplotlib.get_backend())"
    )
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == "svg", out.stderr


def test_list_shows_every_shipped_name_with_its_description() -> None:
    from fjm_cli.io.config import shipped

    r = invoke("list")
    assert r.exit_code == 0
    names = [line.split()[0] for line in r.output.splitlines()]
    assert names == shipped()
    assert "Chebyshev" in next(
        line for line in r.output.splitlines() if line.startswith("paper/cnn")
    )
    doc = json.loads(invoke("list", "scenarios", "--json").stdout)
    assert doc["shipped"] and all(x["name"].startswith("scenarios/") for x in doc["shipped"])


def test_warm_is_a_command_and_its_help_compiles_nothing(tmp_path: Path) -> None:
    env = {**os.environ, "FJM_CACHE_DIR": str(tmp_path / "cache")}
    out = subprocess.run([sys.executable, "-m", "fjm_cli.sim.warm", "--help"], env=env,
                         capture_output=True, text=True)  # fmt: skip
    assert out.returncode == 0 and "kinds" in out.stdout
    assert not (tmp_path / "cache").exists()  # nothing compiled
    one_line(invoke("warm", "bogus"), 2, "unknown kind 'bogus'", "chain-neural")
    r = invoke("warm", "none")
    assert r.exit_code == 0 and "none:" in r.output


def test_warm_says_loaded_only_when_numba_compiled_nothing(tmp_path: Path) -> None:
    """`fjm warm none` compiles into a fresh cache, then loads from it; with numba's own cache
    files gone (another checkout of the same sources, or a new modification time, misses
    numba's cache while fjm's markers stay) it says that it compiled, not that it loaded."""
    env = {**os.environ, "FJM_CACHE_DIR": str(tmp_path / "cache")}

    def warm() -> str:
        out = subprocess.run([sys.executable, "-m", "fjm_cli.sim.warm", "none"], env=env,
                             capture_output=True, text=True, timeout=600)  # fmt: skip
        assert out.returncode == 0, out.stderr
        return next(line for line in out.stdout.splitlines() if line.startswith("  none:"))

    assert "(" not in warm()  # compiled
    assert warm().endswith("(loaded from the cache)")
    index = list((tmp_path / "cache").rglob("*.nbi"))
    assert index
    for f in index:
        f.unlink()
    assert "(compiled: numba's cache did not hold it" in warm()


def test_the_api_takes_sets_and_overlays_like_the_cli(tmp_path: Path) -> None:
    """simulate(..., sets=[...]) is --set (a shipped name, a file or a dict), the same run."""
    import fjm_cli

    sets = ["simulation.duration=0.5", "simulation.steady_state_from=0.2", "simulation.dt=1e-3",
            "controller.gains.k1=2.0"]  # fmt: skip
    by_name = fjm_cli.simulate("paper/cnn", sets=sets, record=False)
    by_dict = fjm_cli.simulate(dict(PAPER_CNN), sets=sets, record=False)
    out = tmp_path / "r"
    r = invoke("run", "paper/cnn", *[x for s in sets for x in ("--set", s)], "--out", out, "-q")
    assert r.exit_code == 0
    cli = json.loads((out / "metrics.json").read_text())
    assert by_name.metrics["itae"] == by_dict.metrics["itae"] == cli["itae"]
    assert set(dir(fjm_cli)) >= {"simulate", "compare", "sweep"}


def _die_mid_result(i: int, v: tuple) -> list:
    """A pool task that leaves half a result in its worker's result pipe and dies: the
    executor's manager thread then blocks reading the rest of it (what ``unstick`` ends)."""
    import gc
    import multiprocessing.queues
    import struct

    q = next(o for o in gc.get_objects() if isinstance(o, multiprocessing.queues.SimpleQueue))
    os.write(q._writer.fileno(), struct.pack("!i", 1000) + b"x" * 10)
    os._exit(1)


def test_a_worker_that_dies_mid_result_does_not_hang_the_sweep(monkeypatch) -> None:
    """The pool notices no dead worker whose result is half-written (its manager thread waits
    for the rest): after STALL seconds the sweep kills the pool and runs the unit again on a
    fresh one, then records it as lost; it never hangs."""
    from fjm_cli.studies import sweep

    monkeypatch.setattr(sweep, "STALL", 2.0)
    got: dict = {}
    t0 = time.monotonic()
    sweep._run_pool([(0, (1.0,))], _die_mid_result, 1, lambda i, v, r: got.update({i: r}))
    assert got[0]["status"] == "error" and got[0]["error"] == sweep.LOST
    assert time.monotonic() - t0 < 120
