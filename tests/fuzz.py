"""A fuzzer of fjm's command line (issue 18), in-process through the typer app.

Three kinds of case, drawn from one seeded generator:
- a shipped experiment file mutated (fields deleted, replaced by hostile values, kinds
  switched, unknown keys, the YAML text cut or tagged), then ``fjm validate`` or ``fjm run``;
- a shipped experiment with random ``--set`` paths (real ones and broken ones) and values;
- random argument lists for every subcommand, options with good and bad values.

A case fails if the command raises anything but SystemExit (a traceback), exits outside 0-4,
or prints invalid JSON under ``--json`` (Infinity and NaN count as invalid). Runs are kept
short (the shipped files are shortened first, and a mutant of more than MAX_STEPS steps is
validated rather than run), so that a case costs milliseconds to a second; that bound is the
harness's, not fjm's. Each case runs in a fresh folder that is removed after it.

    python tests/fuzz.py --cases 10000 --seed 1     # make fuzz
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import shutil
import signal
import sys
import tempfile
import time
import traceback
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
MAX_STEPS = 4_000  # per joint; longer mutants are validated, not run
CASE_SECONDS = 300  # a case still running after this is a hang (a failure); a compile is not


class CaseTimeout(BaseException):
    """Raised by the alarm in a case that runs too long (not an fjm exception)."""


def _alarm(signum: int, frame: Any) -> None:
    raise CaseTimeout()


COMMANDS = ("run", "compare", "sweep", "scenarios", "tune", "plot", "validate", "collect")

HOSTILE: list[Any] = [
    0, -1, 1, 2, 0.5, -0.0, 1e308, -1e308, 5e-324, 1e-300, 2**63, 2**64 + 1, 10**30, True, False,
    None, "", " ", "1e5", "0o17", "1.0e5", ".inf", "-.inf", ".nan", "nan", "inf", "1:30",
    "yes", "~", "a\nb", "x" * 300, "²", "😀", "\x00", "[1]", "{a: 1}", [], [1], [0, 0, 0, 0],
    [1e308] * 4, [[1, 2], [3]], {}, {"kind": "sine"}, {"a": 1}, "chebyshev", "rbf", "chain",
    "neural", "pd", "exact", "model-neural", "none", "plugin", "sine", "multisine",
]  # fmt: skip
TEXT_HOSTILE = [
    "!!timestamp foo", "!!float abc", "!!int x", "!!binary Zm9v", "!!set {a}", "&a [*a]",
    "*nope", "!!python/object:os.system x", "{", "[", "'", '"', ": :", "- - -", "? a",
    "%YAML 1.1\n---", "\t", "1:30", "2026-12-16", "!!str", "<<: *a",
]  # fmt: skip
BAD_PATHS = [
    "", ".", "..", "a..b", "controller.", ".controller", "controller.gains.*",
    "plant.links.².mass", "plant.links.-1.mass", "plant.links.99.mass", "reference.0.offset",
    "plant.initial_state.9", "controller.kind.x", "x" * 200, "name.x", "uncertainty.links.0",
    "controller.approximator.centers.0.0", "simulation.dt.dt",
]  # fmt: skip
METRICS = ["itae", "iae", "ise", "rmse", "max_ss_error", "control_energy", "tau_variation"]


@dataclass
class Summary:
    cases: int = 0
    by_command: Counter = field(default_factory=Counter)
    exit_codes: Counter = field(default_factory=Counter)
    tracebacks: Counter = field(default_factory=Counter)
    bad_codes: Counter = field(default_factory=Counter)
    bad_json: int = 0
    hangs: int = 0
    slowest: list[tuple[float, str]] = field(default_factory=list)
    json_checked: int = 0
    examples: dict[str, list[str]] = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def failures(self) -> int:
        return (
            sum(self.tracebacks.values()) + sum(self.bad_codes.values()) + self.bad_json
            + self.hangs
        )  # fmt: skip

    def report(self) -> str:
        lines = [
            f"fuzz: {self.cases} cases in {self.seconds:.0f} s, "
            f"{sum(self.tracebacks.values())} tracebacks in {len(self.tracebacks)} signatures, "
            f"{sum(self.bad_codes.values())} exit codes outside 0-4, "
            f"{self.bad_json} invalid JSON of {self.json_checked} checked, "
            f"{self.hangs} cases over {CASE_SECONDS} s",
            "  by command: " + ", ".join(f"{k} {v}" for k, v in sorted(self.by_command.items())),
            "  exit codes: " + ", ".join(f"{k}: {v}" for k, v in sorted(self.exit_codes.items())),
        ]
        for t, what in sorted(self.slowest, reverse=True)[:3]:
            lines.append(f"  slow: {t:.1f} s {what}")
        for sig, n in self.tracebacks.most_common():
            lines.append(f"  {n} x {sig}")
            lines += [f"      {e}" for e in self.examples.get(sig, [])[:2]]
        return "\n".join(lines)


# --------------------------------------------------------------------------- the inputs
def shipped() -> list[Path]:
    return sorted(
        p for p in CONFIGS.glob("*/*.yaml") if p.parent.name not in ("scenarios", "campaigns")
    )


def scenarios() -> list[Path]:
    return sorted((CONFIGS / "scenarios").glob("*.yaml"))


def shortened(path: Path) -> dict[str, Any]:
    """A shipped experiment made short: 0.2 s at dt = 1e-3."""
    data = yaml.safe_load(path.read_text()) or {}
    sim = dict(data.get("simulation") or {})
    sim.update(dt=1e-3, duration=0.2, steady_state_from=0.1)
    data["simulation"] = sim
    data.pop("reported", None)
    ref = data.get("reference")
    if isinstance(ref, dict) and "file" in ref:  # the CSV stays where its experiment names it
        data["reference"] = {**ref, "file": str(path.parent / ref["file"])}
    for key in ("parameters", "disturbances"):
        section = (data.get("uncertainty") or {}).get(key) or {}
        for v in section.values() if isinstance(section, dict) else []:
            for item in (v or {}).get("steps", []) if isinstance(v, dict) else []:
                if isinstance(item, dict) and "time" in item:
                    item["time"] = 0.1
    return data


def leaves(d: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix] if prefix else []
    if isinstance(d, dict):
        for k, v in d.items():
            out += leaves(v, (*prefix, k))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            out += leaves(v, (*prefix, i))
    return out


def _get_parent(d: Any, path: tuple) -> Any:
    for k in path[:-1]:
        d = d[k]
    return d


def mutate(rng: random.Random, data: dict[str, Any]) -> dict[str, Any]:
    data = json.loads(json.dumps(data))
    for _ in range(rng.randint(1, 3)):
        paths = leaves(data)
        if not paths:
            data[rng.choice(["name", "x", "plant"])] = rng.choice(HOSTILE)
            continue
        path = rng.choice(paths)
        parent = _get_parent(data, path)
        op = rng.random()
        key = path[-1]
        if op < 0.15 and isinstance(parent, dict):
            del parent[key]
        elif op < 0.25 and isinstance(parent, dict):
            parent[rng.choice(["extra", "kind", "order", "nodes", "gains"])] = rng.choice(HOSTILE)
        elif op < 0.35 and isinstance(parent[key], list):
            parent[key] = parent[key] * rng.randint(0, 3)
        elif (
            op < 0.45 and isinstance(parent[key], int | float) and not isinstance(parent[key], bool)
        ):
            parent[key] = parent[key] * rng.choice([-1, 0, 10, 1e6, 1e-6, 1e300])
        else:
            parent[key] = rng.choice(HOSTILE)
    return data


def corrupt_text(rng: random.Random, text: str) -> str:
    op = rng.random()
    if op < 0.3 and text:
        return text[: rng.randrange(len(text))]
    if op < 0.6:
        lines = text.splitlines()
        i = rng.randrange(len(lines) + 1)
        key = rng.choice(["description", "name", "x", "  order", "plant"])
        lines.insert(i, f"{key}: {rng.choice(TEXT_HOSTILE)}")
        return "\n".join(lines)
    if op < 0.8 and text:
        i = rng.randrange(len(text))
        return text[:i] + rng.choice([*TEXT_HOSTILE, "\x00", "\ufeff", "\t", "é"]) + text[i:]
    return rng.choice(TEXT_HOSTILE)


def steps_of(data: Any) -> float:
    """The run's steps times joints if it validates, else 0 (the command refuses it)."""
    from fjm_cli.io.config import ExperimentError, validate

    try:
        exp = validate(data, "fuzz")
    except (ExperimentError, RecursionError):
        return 0
    return exp.simulation.n_steps * exp.n_joints


def value_text(rng: random.Random) -> str:
    v = rng.choice(HOSTILE + TEXT_HOSTILE)
    if isinstance(v, str) and v in TEXT_HOSTILE:
        return v
    return yaml.safe_dump(v, default_flow_style=True).strip().removesuffix("...").strip()


# ---------------------------------------------------------------------------- the cases
class Case:
    def __init__(self, rng: random.Random, work: Path) -> None:
        self.rng = rng
        self.work = work
        self.files: dict[str, Path] = {}

    def experiment(self, data: dict[str, Any] | None = None, name: str = "e.yaml") -> Path:
        base = data if data is not None else shortened(self.rng.choice(shipped()))
        p = self.work / name
        p.write_text(yaml.safe_dump(base, sort_keys=False))
        return p

    def some_path(self) -> str:
        r = self.rng.random()
        if r < 0.5:
            return str(self.experiment(name=f"x{self.rng.randrange(99)}.yaml"))
        choices = [
            "missing.yaml", str(self.work), "/dev/null", "/dev/zero", "paper/cnn",
            "configs/paper/cnn.yaml",
            str(self.work / "run"), str(self.work / "sweep"), "", "-", "results",
        ]  # fmt: skip
        return self.rng.choice(choices)

    def set_args(self, data: dict[str, Any]) -> list[str]:
        from fjm_cli.io.config import _all_paths

        out = []
        try:
            real = _all_paths(data)
        except Exception:  # the harness's own lookup on a mutant: fall back to bad paths
            real = []
        kinds = [
            p
            for p in real
            if p.endswith(
                (
                    "kind",
                    "reference",
                    "initial_state",
                    "dt",
                    "duration",
                    "record_every",
                    "order",
                    "seed",
                )
            )
        ]
        for _ in range(self.rng.randint(1, 3)):
            r = self.rng.random()
            if kinds and r < 0.3:  # the fields that decide structure and size, more often
                path = self.rng.choice(kinds)
            elif real and r < 0.75:
                path = self.rng.choice(real)
            else:
                path = self.rng.choice(BAD_PATHS)
            sep = "=" if self.rng.random() < 0.95 else self.rng.choice(["", "==", ":"])
            value = value_text(self.rng)
            if self.rng.random() < 0.4:  # a plausible value, so that more cases run
                value = self._plausible(data, path) or value
            out += ["--set", f"{path}{sep}{value}"]
        return out

    def _plausible(self, data: dict[str, Any], path: str) -> str | None:
        node: Any = data
        for k in path.split("."):
            if isinstance(node, dict):
                node = node.get(k)
            elif isinstance(node, list) and k.isascii() and k.isdigit() and int(k) < len(node):
                node = node[int(k)]
            else:
                return None
        if isinstance(node, bool) or node is None:
            return None
        if isinstance(node, int):
            return str(max(1, node + self.rng.choice([-1, 1, 2])))
        if isinstance(node, float):
            return repr(node * self.rng.choice([0.5, 0.9, 1.1, 2.0]))
        if path.endswith("kind"):
            return self.rng.choice(
                [
                    "neural",
                    "pd",
                    "exact",
                    "none",
                    "model-neural",
                    "rbf",
                    "chebyshev",
                    "sine",
                    "multisine",
                    "chain",
                ]
            )
        return None

    def param(self, tune: bool = False) -> str:
        rng = self.rng
        path = rng.choice(
            ["controller.gains.k1", "controller.gains.*", "controller.approximator.order",
             "controller.adaptation.leakage", "controller.approximator.kind",
             "simulation.dt", "plant.mass", "controller.gains.k1+controller.gains.k2",
             "plant.initial_state", "uncertainty.actuator", "name", *BAD_PATHS[:6]]
        )  # fmt: skip
        r = rng.random()
        if tune or r < 0.3:
            lo, hi = rng.choice([(0.5, 3), (1, 5), (3, 1), (0, 0), (-1e308, 1e308), ("a", 2)])
            return f"{path}={lo}..{hi}"
        if r < 0.5:
            return f"{path}={rng.choice([0, 1, 0.5])}:{rng.choice([1, 4, 3.5])}:{rng.randint(0, 3)}"
        if r < 0.9:
            return f"{path}=" + ",".join(value_text(rng) for _ in range(rng.randint(1, 3)))
        return rng.choice([path, f"{path}=", "=1,2", f"{path}=1,,2", f"{path}=[0,0,0,0]"])

    def plugin_case(self) -> tuple[str, list[str]]:
        """A controller plugin: the template or an example, mutated line by line."""
        from fjm_cli.controllers.plugin import template

        rng = self.rng
        src = rng.choice(
            [
                template("fz"),
                (ROOT / "examples/controllers/pd.py").read_text(),
                (ROOT / "examples/controllers/feedback_linearization.py").read_text(),
            ]
        )
        lines = src.splitlines()
        for _ in range(rng.randint(0, 3)):
            i = rng.randrange(len(lines))
            op = rng.random()
            if op < 0.3:
                del lines[i]
            elif op < 0.6:
                lines[i] = lines[i].replace(
                    rng.choice(["0", "1", "w", "x", "p", "dw", "out", "="]),
                    rng.choice(["", "9", "[", "None", "'a'", "1e308"]),
                    1,
                )
            else:
                lines.insert(i, rng.choice(
                    ["STATE_SIZE = 3", "STATE_SIZE = -1", "SIGNALS = 5", "PARAMS = []",
                     "PARAMS = {'a': Param([1])}", "INITIAL_STATE = 'x'", "torque = 3",
                     "import nonexistent_module", "raise SystemExit(7)", "def torque(p):",
                     "    return np.zeros(2)", "    dw[5] = 1.0", "    out[9] = 1.0",
                     "SIGNALS = (('bad name', 'x'),)", "x = 1/0"]))  # fmt: skip
        (self.work / "fz.py").write_text("\n".join(lines) + "\n")
        params = rng.choice([{}, {"kp": 40.0}, {"kp": "x"}, {"nope": 1}, {"kp": -5},
                             {"lam": 5.0}, {"integral": 2}, []])  # fmt: skip
        data = shortened(CONFIGS / "paper" / "cnn.yaml")
        data["controller"] = {"kind": "plugin", "module": "fz.py", "params": params}
        exp = self.experiment(data)
        # mostly validate: it loads and checks the plugin; a run compiles a loop per source
        cmd = "run" if rng.random() < 0.15 else "validate"
        extra = ["--out", str(self.work / "run"), "--json"] if cmd == "run" else []
        return cmd, [cmd, str(exp), *extra]

    def args(self) -> tuple[str, list[str]]:
        rng = self.rng
        if rng.random() < 0.04:
            return self.plugin_case()
        kind = rng.random()
        if kind < 0.35:  # a mutated experiment file
            data = mutate(rng, shortened(rng.choice(shipped())))
            p = self.work / "m.yaml"
            text = yaml.safe_dump(data, sort_keys=False, allow_unicode=rng.random() < 0.5)
            if rng.random() < 0.3:
                text = corrupt_text(rng, text)
            p.write_text(text, errors="surrogateescape")
            runnable = steps_of(data) <= MAX_STEPS and rng.random() < 0.7
            cmd = "run" if runnable else "validate"
            extra = ["--out", str(self.work / "run"), "--json"] if cmd == "run" else []
            return cmd, [cmd, str(p), *extra]
        if kind < 0.6:  # random --set on a shipped experiment
            data = shortened(rng.choice(shipped()))
            p = self.experiment(data)
            cmd = rng.choice(["run", "validate", "run"])
            sets = self.set_args(data)
            extra = ["--out", str(self.work / "run"), "--json"] if cmd == "run" else []
            if cmd == "run" and not self._short_with(data, sets):
                cmd, extra = "validate", []
            return cmd, [cmd, str(p), *sets, *extra]
        cmd = rng.choice(COMMANDS)
        return cmd, [cmd, *getattr(self, f"args_{cmd}")()]

    def _short_with(self, data: dict[str, Any], sets: list[str]) -> bool:
        from fjm_cli.io.config import ExperimentError, apply_overrides

        try:
            merged = apply_overrides(data, sets[1::2], "fuzz")
        except (ExperimentError, RecursionError):
            return True  # refused before anything runs
        except Exception:
            return True  # let the command itself meet it
        return steps_of(merged) <= MAX_STEPS

    # per subcommand: options with good and bad values, in random order and number
    def _options(self, table: dict[str, Any]) -> list[str]:
        out: list[str] = []
        for opt, gen in table.items():
            if self.rng.random() < 0.35:
                v = gen() if callable(gen) else gen
                out += [opt] if v is None else [opt, str(v)]
        self.rng.shuffle(pairs := [out[i : i + 2] for i in range(0, len(out), 2)])
        return [x for pair in pairs for x in pair] if self.rng.random() < 0.2 else out

    def _out(self) -> str:
        return self.rng.choice(
            [str(self.work / "o"), str(self.work / "run"), str(self.work), "/", ".",
             str(self.work / "e.yaml"), str(self.work / "a" / "b")]
        )  # fmt: skip

    def args_run(self) -> list[str]:
        return [self.some_path(), *self._options(
            {"--out": self._out, "--force": None, "--json": None, "-q": None,
             "--overlay": lambda: self.rng.choice([*scenarios(), Path("missing.yaml")])}
        )]  # fmt: skip

    def args_validate(self) -> list[str]:
        return [self.some_path()]

    def args_compare(self) -> list[str]:
        files = [self.some_path() for _ in range(self.rng.randint(0, 3))]
        return [*files, "--no-plots", *self._options(
            {"--out": self._out, "--force": None, "--json": None, "--allow-mismatch": None,
             "--gate": lambda: self.rng.choice(["itae", "itae,max_ss_error", "bogus", ",", ""]),
             "--format": lambda: self.rng.choice(["png", "pdf", "svg"])}
        )]  # fmt: skip

    def args_sweep(self) -> list[str]:
        params = []
        for _ in range(self.rng.randint(0, 2)):
            params += ["-p", self.param()]
        return [self.some_path(), *params, "-j", "1", "--no-plots", *self._options(
            {"--out": self._out, "--json": None, "-q": None,
             "--random": lambda: self.rng.choice([0, 1, 2, -1, "x"]),
             "--seed": lambda: self.rng.choice([0, -1, 2**70]),
             "--batch": lambda: self.rng.choice([0, 1, 2, 10**9]),
             "--metric": lambda: self.rng.choice([*METRICS, "bogus"]),
             "--executor": lambda: self.rng.choice(["local", "bogus"])}
        )]  # fmt: skip

    def args_tune(self) -> list[str]:
        params = []
        for _ in range(self.rng.randint(0, 2)):
            params += ["-p", self.param(tune=True)]
        objective = self.rng.choice(
            ["itae", "itae/0", "itae+0.1*tau_variation", "bogus", "", "itae**2", "(itae",
             "itae" + "+itae" * 200, "1/itae", "-itae", "itae/(iae-iae)"]
        )  # fmt: skip
        if self.rng.random() < 0.2:  # a folder whose study.db is damaged, empty or missing
            out = self.work / "o"
            out.mkdir(exist_ok=True)
            junk = [b"", b"junk" * 50, b"SQLite format 3\x00" + b"\x07" * 600]
            (out / "study.db").write_bytes(self.rng.choice(junk))
        return [self.some_path(), *params, "--objective", objective, "-j", "1",
                "--trials", str(self.rng.choice([1, 2, 0, -1])), *self._options(
            {"--out": self._out, "-q": None,
             "--constraint": lambda: self.rng.choice(
                 ["max_abs_tau<=0.5", "itae<=-1", "itae", "itae<=x", "itae<=1e999"]),
             "--sampler": lambda: self.rng.choice(["tpe", "cmaes", "bogus"]),
             "--seed": lambda: self.rng.choice([0, 1, -5])}
        )]  # fmt: skip

    def args_scenarios(self) -> list[str]:
        ctrl = [self.some_path() for _ in range(self.rng.randint(0, 2))]
        sc = []
        for _ in range(self.rng.randint(0, 2)):
            sc += ["-S", str(self.rng.choice([*scenarios(), Path("missing.yaml")]))]
        return [*ctrl, *sc, "--no-plots", *self._options(
            {"--out": self._out, "--force": None, "--json": None, "-q": None}
        )]  # fmt: skip

    def args_plot(self) -> list[str]:
        if self.rng.random() < 0.5:
            self._make_run()
        target = self.rng.choice(
            [str(self.work / "run"), str(self.work / "run" / "trace.h5"), str(self.work),
             "missing", "/dev/null", str(self.work / "e.yaml")]
        )  # fmt: skip
        return [target, *self._options(
            {"--out": self._out, "--force": None, "-q": None,
             "--format": lambda: self.rng.choice(["png", "pdf", "jpg"]),
             "--metric": lambda: self.rng.choice([*METRICS, "bogus"])}
        )]  # fmt: skip

    def args_collect(self) -> list[str]:
        if self.rng.random() < 0.5:
            self._make_run()
            if self.rng.random() < 0.5:
                victim = self.work / "run" / self.rng.choice(["metrics.json", "config.yaml"])
                victim.write_text(self.rng.choice(["[1]", "x: [", "!!timestamp a", '"s"', ""]))
        folders = [self.rng.choice([str(self.work), "missing", str(self.work / "e.yaml")])]
        return [*folders, *self._options(
            {"--out": lambda: self.rng.choice(
                [str(self.work / "t.csv"), str(self.work / "t.parquet"), str(self.work / "t.txt"),
                 str(self.work / "run" / "metrics.json"), str(self.work)]),
             "--force": None}
        )]  # fmt: skip

    def _make_run(self) -> None:
        from typer.testing import CliRunner

        from fjm_cli.cli.main import app

        exp = self.experiment(shortened(CONFIGS / "paper" / "cnn.yaml"))
        CliRunner().invoke(app, ["run", str(exp), "--out", str(self.work / "run"), "-q"])


# ------------------------------------------------------------------------------ running
def _signature(exc: BaseException) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    ours = [f for f in tb if "fjm_cli" in f.filename] or tb
    last = ours[-1] if ours else None
    where = f"{Path(last.filename).name}:{last.lineno}" if last else "?"
    return f"{type(exc).__name__} at {where}"


def _strict_json(text: str) -> bool:
    def refuse(c: str) -> None:
        raise ValueError(c)

    try:
        json.loads(text, parse_constant=refuse)
    except ValueError:
        return False
    return True


def run_fuzz(cases: int, seed: int, progress: bool = False, first: int = 0) -> Summary:
    """Run ``cases`` cases from ``seed``; return the totals."""
    import matplotlib

    matplotlib.use("Agg")
    from typer.testing import CliRunner

    from fjm_cli.cli.main import app

    runner = CliRunner()
    summary = Summary()
    start = time.monotonic()
    top = Path(tempfile.mkdtemp(prefix="fjm-fuzz-"))
    here = Path.cwd()
    os.environ.setdefault("CI", "true")  # no progress bars
    try:
        os.chdir(top)
        for n in range(first, first + cases):
            rng = random.Random(f"{seed}-{n}")
            work = top / f"case-{n}"
            work.mkdir()
            case = Case(rng, work)
            try:
                cmd, args = case.args()
            except Exception as err:  # the harness's own failure is not fjm's
                raise RuntimeError(f"case {n}: the fuzzer failed to build its input") from err
            t0 = time.monotonic()
            signal.signal(signal.SIGALRM, _alarm)
            signal.alarm(CASE_SECONDS)
            try:
                result = runner.invoke(app, args, catch_exceptions=True)
            except CaseTimeout:
                summary.cases += 1
                summary.hangs += 1
                summary.examples.setdefault("hang", []).append(f"case {n}: {args!r}"[:400])
                continue
            finally:
                signal.alarm(0)
            took = time.monotonic() - t0
            summary.slowest = sorted([*summary.slowest, (took, f"case {n}: {args!r}"[:300])])[-3:]
            summary.cases += 1
            summary.by_command[cmd] += 1
            summary.exit_codes[result.exit_code] += 1
            exc = result.exception
            if exc is not None and not isinstance(exc, SystemExit):
                sig = _signature(exc)
                summary.tracebacks[sig] += 1
                summary.examples.setdefault(sig, []).append(f"case {n}: {args!r}"[:400])
                if progress:
                    print(f"case {n}: {sig}: {args!r}"[:600], file=sys.stderr, flush=True)
            elif result.exit_code not in (0, 1, 2, 3, 4):
                summary.bad_codes[result.exit_code] += 1
                sig = f"exit {result.exit_code}"
                summary.examples.setdefault(sig, []).append(f"case {n}: {args!r}"[:400])
                if progress:
                    print(f"case {n}: {sig}: {args!r}"[:600], file=sys.stderr, flush=True)
            if "--json" in args and result.exit_code in (0, 1, 3) and exc is None:
                summary.json_checked += 1
                if not _strict_json(result.stdout):
                    summary.bad_json += 1
                    summary.examples.setdefault("json", []).append(f"case {n}: {args!r}"[:400])
            with contextlib.suppress(OSError):
                shutil.rmtree(work)
            for stray in top.iterdir():  # what a case wrote beside its folder (results/, ...)
                if not stray.name.startswith("case-"):
                    shutil.rmtree(stray, ignore_errors=True) if stray.is_dir() else stray.unlink()
            if progress and (n + 1) % 250 == 0:
                el = time.monotonic() - start
                print(f"{n + 1}/{cases} cases, {summary.failures} failures, {el:.0f} s",
                      file=sys.stderr, flush=True)  # fmt: skip
    finally:
        os.chdir(here)
        shutil.rmtree(top, ignore_errors=True)
    summary.seconds = time.monotonic() - start
    return summary


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--start", type=int, default=0, help="the first case (to replay one)")
    a = ap.parse_args()
    summary = run_fuzz(a.cases, a.seed, progress=True, first=a.start)
    print(summary.report())
    return 0 if summary.failures == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
