"""The README and docs/ stay true: the field reference is the one generated from the models,
and every code block of every page runs as written (console commands, the YAML examples, the
Python blocks); every link between the pages points to a page that exists."""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fjm_cli.io.fields import reference_markdown

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"^```(\w+)\n(.*?)^```", re.S | re.M)
LINK = re.compile(r"\]\(([^)#]+\.md)(#[^)]*)?\)")


def blocks(kind: str, pages: list[Path] = PAGES) -> list[str]:
    return [body for p in pages for k, body in BLOCK.findall(p.read_text()) if k == kind]


def commands() -> list[tuple[str, int]]:
    """Every `$ ...` line of the console blocks (continuations joined), with the exit code its
    comment promises (``exit N``; 0 otherwise)."""
    out = []
    for body in blocks("console"):
        for cmd in body.replace("\\\n", " ").splitlines():
            if cmd.startswith("$ "):
                code = re.search(r"#.*\bexit (\d)", cmd)
                out.append((cmd[2:].split(" #")[0].strip(), int(code[1]) if code else 0))
    return out


def test_field_reference_is_current():
    text = (ROOT / "docs" / "experiment-files.md").read_text()
    block = text.split("<!-- fields:start -->\n", 1)[1].split("<!-- fields:end -->", 1)[0]
    assert block.strip() == reference_markdown().strip()


def test_readme_gives_the_two_setup_commands():
    (setup,) = [b for b in blocks("sh", [README]) if "make paper" in b]
    assert "make test" in setup


def test_the_readme_is_a_short_path_and_its_links_hold():
    """The README stays short (the rest is in docs/), names no file a user does not have, and
    every Markdown link of every page points to a page that exists, its anchor to a heading."""
    text = README.read_text()
    assert len(text.split()) < 1200
    for page in PAGES:
        body = page.read_text()
        assert "notes.md" not in body and "DESIGN.md" not in body, page
        for target, anchor in LINK.findall(body):
            dest = (page.parent / target).resolve()
            assert dest.is_file(), (page.name, target)
            if anchor:
                heads = re.findall(r"^#+ (.*)$", dest.read_text(), re.M)
                slugs = {re.sub(r"[^\w\- ]", "", h).lower().replace(" ", "-") for h in heads}
                assert anchor[1:] in slugs, (page.name, target, anchor)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    """A folder with the project's configs and Makefile, as a user's checkout has them."""
    d = tmp_path_factory.mktemp("readme")
    shutil.copytree(ROOT / "configs", d / "configs")
    shutil.copytree(ROOT / "examples", d / "examples")
    shutil.copy(ROOT / "Makefile", d / "Makefile")
    shutil.copy(ROOT / "pyproject.toml", d / "pyproject.toml")
    return d


def test_every_console_command_runs_as_written(workdir, monkeypatch):
    """Each `fjm ...` line through the same typer app the `fjm` script runs (in-process, to
    spare an interpreter start per line), from a checkout-like folder."""
    from typer.testing import CliRunner

    from fjm_cli.cli.main import app

    monkeypatch.chdir(workdir)
    runner = CliRunner()
    cmds = commands()
    took = []
    assert len(cmds) >= 12
    for cmd, code in cmds:
        argv = shlex.split(cmd)
        if argv[0] == ".":
            continue  # activating the venv: the test runs in it
        if argv[0] == "make":  # the targets exist (they run in CI and by hand, not here)
            out = subprocess.run(["make", "-n", *argv[1:]], cwd=workdir, capture_output=True)
            assert out.returncode == 0, (cmd, out.stderr)
            continue
        assert argv[0] == "fjm", cmd
        t0 = time.monotonic()
        res = runner.invoke(app, argv[1:])
        assert res.exit_code == code, (cmd, res.output[-3000:])
        took.append((round(time.monotonic() - t0, 1), cmd[:60]))
    print(sorted(took)[-5:])


def test_the_yaml_example_is_a_valid_overlay(workdir):
    (example,) = [b for b in blocks("yaml") if b.startswith("uncertainty:")]
    f = workdir / "example-overlay.yaml"
    f.write_text(example)
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "fjm_cli.cli.main",
            "validate",
            "configs/paper/cnn.yaml",
            "--overlay",
            str(f),
        ],
        cwd=workdir,
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr


def test_the_chain_example_is_a_valid_experiment(workdir):
    """The chain section's YAML runs as written (for 12 s, past its mass step)."""
    (example,) = [b for b in blocks("yaml") if b.startswith("name: my-arm")]
    f = workdir / "my-arm.yaml"
    f.write_text(example)
    out = subprocess.run(
        [sys.executable, "-m", "fjm_cli.cli.main", "run", str(f), "-q", "--out", "my-arm",
         "--set", "simulation.duration=12.0", "--set", "simulation.steady_state_from=6.0"],
        cwd=workdir, capture_output=True, text=True,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr


def test_every_python_block_runs(workdir):
    """After `make paper` (its recipe, run here without figures), every Python block runs."""
    paper = [
        sys.executable,
        "-m",
        "fjm_cli.cli.main",
        "compare",
        "configs/paper/cnn.yaml",
        "configs/paper/rbf.yaml",
        "configs/paper/rbf-liu.yaml",
        "--out",
        "results/paper",
        "--force",
        "--no-plots",
        "-q",
    ]
    subprocess.run(paper, cwd=workdir, check=True)
    pys = blocks("python")
    assert len(pys) >= 2
    for code in pys:
        out = subprocess.run(
            [sys.executable, "-c", code], cwd=workdir, capture_output=True, text=True
        )
        assert out.returncode == 0, (code, out.stderr[-2000:])


def test_the_space_example_is_a_valid_space(tmp_path):
    from fjm_cli.studies.campaign import load_space

    (example,) = [b for b in blocks("yaml") if b.startswith("name: my-space")]
    f = tmp_path / "space.yaml"
    f.write_text(example)
    space = load_space(f)
    assert [d.path for d in space.dists] == [
        "uncertainty.parameters.mass.steps.0.change",
        "reference.amplitude",
    ]
