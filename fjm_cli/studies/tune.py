"""Gain tuning by optimisation (``fjm tune``): an Optuna study on SQLite, resumable, with the
sweep's executors and results format. No typer here.

A tune folder holds ``tune.yaml`` (base experiment, parameters, objective, sampler, seed),
``study.db`` (Optuna's RDB storage: the source of truth), ``sweep.yaml`` and ``results.csv``
(every finished trial in the sweep format, so ``fjm plot`` reads it), and at the end
``best.yaml``, ``convergence.png`` and ``importance.png``.

Trials are asked and told by this process alone; workers only simulate. The sampler is
re-seeded before each ask with ``seed + k``, k the number of trials finished so far, so the
k-th suggestion depends only on the finished history: a study killed and resumed with one job
asks exactly what an uninterrupted one would. A trial in flight when the tuner died is marked
FAIL on resume (lost) and asked again. A diverged trial is PRUNED with its time; a trial whose
settings are invalid is PRUNED with its error; neither is ever a good objective value.
"""

from __future__ import annotations

import ast
import json
import math
import operator
import os
import re
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from fjm_cli.core.metric_names import METRIC_KEYS
from fjm_cli.io.atomic import write_manifest, write_text
from fjm_cli.io.config import dump_yaml, load_yaml, set_path, validate
from fjm_cli.studies.sweep import (
    LOCK,
    SPEC,
    Param,
    RestartingPool,
    Spec,
    SweepError,
    SweepFolder,
    lost_rows,
    parse_param,
    run_point,
)

TUNE, DB = "tune.yaml", "study.db"
SAMPLERS = ("tpe", "cmaes")
MAX_TRIALS = 100_000


class TuneError(SweepError):
    """Bad tuning input (exit 2), found before any trial runs."""


# --------------------------------------------------------------------------- expressions
_OPS: dict[type, Callable[[float, float], float]] = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
}
_CMP = {ast.LtE: "<=", ast.Lt: "<", ast.GtE: ">=", ast.Gt: ">"}


@dataclass(frozen=True)
class Expression:
    """An arithmetic expression of metrics keys and numbers (+, -, *, /), e.g.
    ``itae+0.1*tau_variation``."""

    text: str
    tree: ast.expr

    @property
    def metrics(self) -> set[str]:
        return {n.id for n in ast.walk(self.tree) if isinstance(n, ast.Name)}

    def __call__(self, m: dict[str, Any]) -> float:
        def ev(node: ast.expr) -> float:
            if isinstance(node, ast.Constant):
                return float(node.value)
            if isinstance(node, ast.Name):
                v = m.get(node.id)
                return math.nan if v is None else float(v)
            if isinstance(node, ast.UnaryOp):
                return -ev(node.operand) if isinstance(node.op, ast.USub) else ev(node.operand)
            assert isinstance(node, ast.BinOp)
            left, right = ev(node.left), ev(node.right)
            if isinstance(node.op, ast.Div) and right == 0.0:
                return math.nan  # no value: the trial is recorded, never the best
            try:
                return _OPS[type(node.op)](left, right)
            except OverflowError:
                return math.nan

        return ev(self.tree)


MAX_EXPRESSION = 1000  # characters of an objective or constraint
MAX_TERMS = 100  # metrics, numbers and operators in one


def _parse(text: str, what: str) -> ast.expr:
    """The syntax tree of a short expression (bounded before Python's parser sees it)."""
    if len(text) > MAX_EXPRESSION:
        raise TuneError(f"{what}: {len(text)} characters; at most {MAX_EXPRESSION}")
    if sum(text.count(c) for c in "+-*/<>=") + len(re.findall(r"\w+", text)) > 2 * MAX_TERMS:
        raise TuneError(f"{what}: more than {MAX_TERMS} terms; write a shorter expression")
    if text.count("(") > 32:
        raise TuneError(f"{what}: nested too deeply (more than 32 parentheses)")
    try:
        return ast.parse(text.strip(), mode="eval").body
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        raise TuneError(
            f"{what} {text[:60]!r}: does not parse (use metrics, numbers, + - * /)"
        ) from None


def parse_expression(text: str, what: str = "--objective") -> Expression:
    """An Expression, or a TuneError naming what does not parse or is not a metric."""
    try:
        tree = _parse(text, what)
    except SyntaxError:
        raise TuneError(
            f"{what} {text!r}: does not parse (use metrics, numbers, + - * /)"
        ) from None
    allowed = (ast.Name, ast.Load, ast.BinOp, ast.UnaryOp, ast.UAdd, ast.USub, *_OPS)
    for node in ast.walk(tree):
        number = isinstance(node, ast.Constant) and type(node.value) in (int, float)
        if not (number or isinstance(node, allowed)):
            raise TuneError(f"{what} {text!r}: only metrics, numbers and + - * / are allowed")
        if number and not _finite(node.value):
            raise TuneError(f"{what} {text!r}: {node.value!r:.20} is not a finite number")
    expr = Expression(text.strip(), tree)
    bad = sorted(expr.metrics - set(METRIC_KEYS))
    if bad:
        raise TuneError(
            f"{what} {text!r}: unknown metric {', '.join(bad)}; "
            f"choose from {', '.join(METRIC_KEYS)}"
        )
    if not expr.metrics:
        raise TuneError(f"{what} {text!r}: names no metric")
    return expr


@dataclass(frozen=True)
class Constraint:
    """``expression <= bound`` (or <, >=, >); ``violation(m)`` is <= 0 when it holds."""

    text: str
    lhs: Expression
    op: str
    bound: float

    def violation(self, m: dict[str, Any]) -> float:
        v = self.lhs(m)
        if math.isnan(v):
            return math.inf
        return v - self.bound if self.op in {"<=", "<"} else self.bound - v


def parse_constraint(text: str) -> Constraint:
    try:
        tree = _parse(text, "--constraint")
    except SyntaxError:
        raise TuneError(f"--constraint {text!r}: does not parse, e.g. max_abs_tau<=0.5") from None
    if not (isinstance(tree, ast.Compare) and len(tree.ops) == 1 and type(tree.ops[0]) in _CMP):
        raise TuneError(f"--constraint {text!r}: expected EXPRESSION <= NUMBER (or <, >=, >)")
    right = tree.comparators[0]
    sign = 1.0
    if isinstance(right, ast.UnaryOp) and isinstance(right.op, ast.USub | ast.UAdd):
        sign = -1.0 if isinstance(right.op, ast.USub) else 1.0
        right = right.operand
    number = isinstance(right, ast.Constant) and type(right.value) in (int, float)
    if not number or not _finite(right.value):
        raise TuneError(f"--constraint {text!r}: the right side must be a number (finite)")
    lhs = parse_expression(ast.unparse(tree.left), "--constraint")
    return Constraint(text.strip(), lhs, _CMP[type(tree.ops[0])], sign * float(right.value))


def _finite(value: float) -> bool:
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


# -------------------------------------------------------------------------------- the study
@dataclass(frozen=True)
class TuneSpec:
    params: tuple[Param, ...]
    objective: Expression
    constraints: tuple[Constraint, ...]
    trials: int
    sampler: str
    seed: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "params": [{"path": p.label, "range": [p.low, p.high]} for p in self.params],
            "objective": self.objective.text,
            "constraints": [c.text for c in self.constraints],
            "sampler": self.sampler,
            "seed": self.seed,
        }

    @property
    def sweep_spec(self) -> Spec:
        return Spec(self.params, random=self.trials, seed=self.seed)


def parse_tune(
    specs: list[str],
    base: dict[str, Any],
    objective: str,
    constraints: list[str],
    trials: int,
    sampler: str,
    seed: int,
) -> TuneSpec:
    """Check everything before any trial runs."""
    if not specs:
        raise TuneError("tuning needs at least one --param PATH=LO..HI")
    for s in specs:
        if not parse_param(s, base).is_range:
            raise TuneError(f"--param {s!r}: tuning takes a range PATH=LO..HI")
    from fjm_cli.studies.sweep import parse_spec

    params = parse_spec(specs, base, 1, seed).params  # the sweep's checks of paths and ranges
    if sampler not in SAMPLERS:
        raise TuneError(f"--sampler {sampler!r}: choose from {', '.join(SAMPLERS)}")
    if not 1 <= trials <= MAX_TRIALS:
        raise TuneError(f"--trials {trials}: expected 1 to {MAX_TRIALS}")
    return TuneSpec(
        tuple(params),
        parse_expression(objective),
        tuple(parse_constraint(c) for c in constraints),
        trials,
        sampler,
        seed,
    )


def _sampler(spec: TuneSpec, k: int):
    import optuna

    seed = spec.seed + k
    if spec.sampler == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    if not spec.constraints or _has_set_constraint():
        return optuna.samplers.TPESampler(seed=seed)
    cons = lambda ft: ft.user_attrs.get("constraints", [0.0])  # noqa: E731 (optuna < 5)
    return optuna.samplers.TPESampler(seed=seed, constraints_func=cons)


def _has_set_constraint() -> bool:
    import optuna

    return hasattr(optuna.trial.Trial, "set_constraint")


@dataclass
class TuneProgress:
    done: int = 0
    total: int = 0
    diverged: int = 0
    errors: int = 0
    resumed: int = 0
    lost: int = 0
    best: float | None = None


def _finished(study) -> list:
    from optuna.trial import TrialState

    return [
        t
        for t in study.get_trials(deepcopy=False)
        if t.state in (TrialState.COMPLETE, TrialState.PRUNED)
    ]


def _values(spec: TuneSpec, params: dict[str, float]) -> tuple[float, ...]:
    return tuple(params[p.label] for p in spec.params)


def run_tune(
    base_path: str | Path,
    specs: list[str],
    out: Path,
    objective: str,
    constraints: list[str] | None = None,
    trials: int = 50,
    jobs: int | None = None,
    seed: int = 0,
    sampler: str = "tpe",
    overrides: list[str] | None = None,
    overlays: list[str | Path] | None = None,
    executor: str = "local",
    scheduler: str | None = None,
    on_progress: Callable[[TuneProgress], None] | None = None,
    evaluate: Callable[..., dict[str, Any]] | None = None,
) -> tuple[Path, TuneProgress]:
    """Run (or continue) a study into ``out``; returns the folder and the progress.

    ``evaluate(index, values) -> row`` replaces the simulation (tests); it must be picklable
    for a pool.
    """
    import optuna
    from optuna.trial import TrialState

    from fjm_cli.io.config import apply_overrides, read_with_overlays

    source = " + ".join([str(base_path), *map(str, overlays or [])])
    raw = apply_overrides(read_with_overlays(base_path, overlays), overrides or [], source)
    base = validate(raw, source).to_dict()
    spec = parse_tune(specs, base, objective, constraints or [], trials, sampler, seed)
    if jobs is not None and jobs < 1:
        raise TuneError(f"--jobs {jobs}: needs at least 1 worker")
    jobs = min(jobs or os.cpu_count() or 1, os.cpu_count() or 1)
    out = Path(out)
    sf = SweepFolder(out, spec.sweep_spec, base, source)
    from fjm_cli.io.provenance import provenance

    manifest = {"base": base, "source": source, "tune": spec.to_dict(), "provenance": provenance()}
    _prepare(out, manifest, sf)
    try:
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        study = _open_study(out, sf)
        prog = TuneProgress(total=spec.trials)
        for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
            study.tell(t.number, state=TrialState.FAIL)  # in flight when the tuner died
            prog.lost += 1
        finished = _finished(study)
        prog.resumed = prog.done = len(finished)
        _count(prog, finished, spec)
        _write_rows(sf, spec, study)
        task = evaluate or partial(run_point, base, spec.sweep_spec, source=source, trace_dir=None)
        if executor == "dask":
            _tune_dask(study, spec, task, scheduler, jobs, sf, prog, on_progress)
        else:
            _tune_local(study, spec, task, jobs, sf, prog, on_progress)
        _write_rows(sf, spec, study)
        finish(out, spec, study, base)
        return out, prog
    finally:
        sf.unlock()


def _open_study(out: Path, sf: SweepFolder):
    """The study of ``out/study.db``. A folder whose results.csv holds trials but whose
    study.db is missing, empty, damaged or without them is refused: the study would start
    over and the rows rebuilt from it would drop the old ones."""
    import optuna

    db = out / DB
    rows = _result_rows(sf)
    if db.exists() and db.stat().st_size > 0:
        with open(db, "rb") as fh:
            if fh.read(16) != b"SQLite format 3\x00":
                raise TuneError(f"{db}: not an SQLite database (damaged?); choose another --out")
    elif rows:
        what = "is empty" if db.exists() else "is missing"
        raise TuneError(
            f"{db}: {what}, but results.csv holds {rows} trial(s); the study cannot resume "
            "without it. Restore study.db, or choose another --out"
        )
    storage = f"sqlite:///{db.resolve()}"
    try:
        study = optuna.create_study(
            study_name="fjm", storage=storage, direction="minimize", load_if_exists=True
        )
        n = len(study.get_trials(deepcopy=False))
    except Exception as err:  # sqlalchemy's DatabaseError and kin: a damaged file
        if isinstance(err, OSError | KeyboardInterrupt):
            raise
        reason = str(err).splitlines()[0][:160] or type(err).__name__
        raise TuneError(f"{db}: not a readable study ({reason}); choose another --out") from None
    if rows and n < rows:
        raise TuneError(
            f"{db}: holds {n} trial(s), but results.csv holds {rows}; the study does not "
            "match its rows (replaced?). Restore study.db, or choose another --out"
        )
    return study


def _result_rows(sf: SweepFolder) -> int:
    """Data rows in results.csv (0 when it is absent)."""
    try:
        with open(sf.results, "rb") as fh:
            return max(0, sum(1 for line in fh if line.strip()) - 1)
    except FileNotFoundError:
        return 0


def _prepare(out: Path, manifest: dict[str, Any], sf: SweepFolder) -> None:
    from fjm_cli.io.atomic import MANIFEST, check_target, clean_start

    check_target(out)
    if out.exists() and not out.is_dir():
        raise TuneError(f"{out}: exists and is not a folder")
    f = out / TUNE
    if f.exists():
        from fjm_cli.io.config import parse_yaml_file

        old = parse_yaml_file(f, "tune manifest") or {}
        if not isinstance(old, dict):
            raise TuneError(f"{f}: not a tune manifest (damaged?); choose another --out")
        for key in ("base", "tune"):
            if json.dumps(old.get(key), sort_keys=True) != json.dumps(
                manifest[key], sort_keys=True
            ):
                what = "base experiment" if key == "base" else "tuning spec"
                raise TuneError(
                    f"{out}: holds a study with a different {what}; choose another --out"
                )
        sf.lock()
    else:
        clean_start(out, (MANIFEST, TUNE, SPEC))  # of a study killed while it made it
        if out.is_dir() and any(p.name not in {LOCK, MANIFEST} for p in out.iterdir()):
            raise TuneError(f"{out}: not empty and not a tune folder")
        sf.lock()
        write_manifest(out, "tune")
        write_text(f, dump_yaml(manifest))  # first: it makes the folder this study's
    if not (out / SPEC).is_file():  # a new study, or one killed before the sweep's spec
        write_text(out / SPEC, dump_yaml(sf.manifest()))


def _count(prog: TuneProgress, trials: list, spec: TuneSpec) -> None:
    for t in trials:
        prog.diverged += t.user_attrs.get("status") == "diverged"
        prog.errors += t.user_attrs.get("status") == "error"
    best = _best(trials, spec)
    prog.best = None if best is None else best.value


def _best(trials: list, spec: TuneSpec):
    from optuna.trial import TrialState

    ok = [
        t for t in trials if t.state == TrialState.COMPLETE and t.user_attrs.get("feasible", True)
    ]
    return min(ok, key=lambda t: (t.value, t.number)) if ok else None


def _tell(study, trial, spec: TuneSpec, row: dict[str, Any]) -> float | None:
    """Record a finished trial: COMPLETE with its objective, or PRUNED (diverged, invalid,
    or, for CMA-ES, infeasible). Returns the objective if the trial may be the best."""
    from optuna.trial import TrialState

    keep = {k: row.get(k) for k in ("status", "t_end", "diverged_at", "error", *METRIC_KEYS)}
    for k, v in keep.items():
        trial.set_user_attr(k, v)
    if row.get("status") != "ok":
        study.tell(trial, state=TrialState.PRUNED)
        return None
    value = spec.objective(row)
    violations = [c.violation(row) for c in spec.constraints]
    feasible = all(v <= 0 for v in violations)
    trial.set_user_attr("feasible", feasible)
    trial.set_user_attr("constraints", violations or [0.0])
    if violations and spec.sampler == "tpe" and _has_set_constraint():
        for c, v in zip(spec.constraints, violations, strict=True):
            trial.set_constraint(c.text, v)  # optuna >= 5: the sampler reads them
    if not math.isfinite(value) or (not feasible and spec.sampler == "cmaes"):
        study.tell(trial, state=TrialState.PRUNED)
        return None
    study.tell(trial, value)
    return value if feasible else None


def _ask(study, spec: TuneSpec, k: int):
    study.sampler = _sampler(spec, k)
    trial = study.ask()
    params = {
        p.label: trial.suggest_int(p.label, p.low, int(p.high))
        if isinstance(p.low, int)
        else trial.suggest_float(p.label, p.low, p.high)
        for p in spec.params
    }
    return trial, params


def _drive(study, spec: TuneSpec, task, width: int, submit, first_done, sf, prog, cb) -> None:
    """Keep ``width`` trials in flight until the study has ``spec.trials`` finished ones:
    ask, ``submit(task, number, values)``, and tell each of ``first_done(futures)``."""
    pending: dict[Any, tuple] = {}
    while prog.done < spec.trials or pending:
        while len(pending) < width and prog.done + len(pending) < spec.trials:
            trial, params = _ask(study, spec, prog.done + len(pending))
            values = _values(spec, params)
            pending[submit(task, trial.number, values)] = (trial, values)
        for fut in first_done(list(pending)):
            trial, values = pending.pop(fut)
            try:
                row = fut.result()
            except BrokenProcessPool:  # its worker died: an error trial, the study goes on
                row = lost_rows(trial.number, "the worker process died during this trial")
            value = _tell(study, trial, spec, row)
            sf.append(trial.number, values, row)
            prog.done += 1
            prog.diverged += row.get("status") == "diverged"
            prog.errors += row.get("status") == "error"
            if value is not None and (prog.best is None or value < prog.best):
                prog.best = value
            if cb:
                cb(prog)


def _run_now(task, *args) -> Future:
    fut: Future = Future()
    fut.set_result(task(*args))
    return fut


def _tune_local(study, spec, task, jobs, sf, prog, cb) -> None:
    if jobs == 1:  # in this process, one trial at a time (the reproducible mode)
        _drive(study, spec, task, 1, _run_now, lambda futs: futs, sf, prog, cb)
        return
    with RestartingPool(jobs) as pool:
        try:
            _drive(
                study,
                spec,
                task,
                jobs,
                pool.submit,
                lambda futs: wait(futs, return_when=FIRST_COMPLETED)[0],
                sf,
                prog,
                cb,
            )
        except BaseException:
            pool.shutdown(wait=False)
            raise


def _tune_dask(study, spec, task, scheduler, jobs, sf, prog, cb) -> None:
    from fjm_cli.studies.sweep import dask_client

    with dask_client(scheduler) as client:
        from distributed import wait as dwait

        width = max(jobs, sum(client.nthreads().values()) or 1)
        _drive(
            study,
            spec,
            task,
            width,
            lambda task, *args: client.submit(task, *args, pure=False),
            lambda futs: dwait(futs, return_when="FIRST_COMPLETED").done,
            sf,
            prog,
            cb,
        )


def _write_rows(sf: SweepFolder, spec: TuneSpec, study) -> None:
    """results.csv from the study (the source of truth): one row per finished trial."""
    rows = {}
    for t in _finished(study):
        if not all(p.label in t.params for p in spec.params):
            continue
        values = _values(spec, t.params)
        row = {
            k: t.user_attrs.get(k)
            for k in ("status", "t_end", "diverged_at", "error", *METRIC_KEYS)
        }
        rows[t.number] = {
            "point": t.number,
            **dict(zip([p.label for p in spec.params], values, strict=True)),
            **row,
        }
    import csv
    import io

    from fjm_cli.studies.sweep import _cell

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(sf.header)
    for i in sorted(rows):
        w.writerow([_cell(rows[i].get(h)) for h in sf.header])
    write_text(sf.results, buf.getvalue())


# ------------------------------------------------------------------------------ the results
def best_experiment(base: dict[str, Any], spec: TuneSpec, params: dict[str, float]) -> dict:
    """The base experiment with the best parameters set (every path of each parameter)."""
    data = json.loads(json.dumps(base))
    for p in spec.params:
        for keys in p.paths:
            set_path(data, list(keys), params[p.label], "best.yaml", p.label)
    data["name"] = f"{base.get('name', 'experiment')}-tuned"[:80]
    data["description"] = f"tuned by fjm tune: minimise {spec.objective.text}"
    data["reported"] = {}
    return validate(data, "best.yaml").to_dict()


def finish(out: Path, spec: TuneSpec, study, base: dict[str, Any]) -> dict | None:
    """best.yaml, convergence.png and importance.png; returns the best trial's summary."""
    trials = _finished(study)
    best = _best(trials, spec)
    if best is None:
        return None
    exp = best_experiment(base, spec, best.params)
    metrics = {k: best.user_attrs.get(k) for k in METRIC_KEYS}
    head = (
        f"# best of {len(trials)} trials (trial {best.number}): {spec.objective.text} = "
        f"{best.value!r}\n# metrics of that trial: {json.dumps(metrics)}\n"
    )
    write_text(out / "best.yaml", head + dump_yaml(exp))
    _figures(out, spec, study, trials)
    return {"trial": best.number, "value": best.value, "params": best.params, "metrics": metrics}


def _figures(out: Path, spec: TuneSpec, study, trials: list) -> None:
    from optuna.trial import TrialState

    from fjm_cli.viz.plotting import _save, plt

    fig, ax = plt.subplots(figsize=(7, 4))
    done = sorted(trials, key=lambda t: t.number)
    xs = [i for i, t in enumerate(done) if t.state == TrialState.COMPLETE]
    ys = [t.value for t in done if t.state == TrialState.COMPLETE]
    ax.plot(xs, ys, "o", ms=3.5, color="#4c72b0", alpha=0.7, label="trial")
    best, run = [], math.inf
    for t in done:
        if t.state == TrialState.COMPLETE and t.user_attrs.get("feasible", True):
            run = min(run, t.value)
        best.append(run)
    ax.step(range(len(done)), best, where="post", color="#c44e52", lw=1.6, label="best so far")
    bad = [i for i, t in enumerate(done) if t.state == TrialState.PRUNED]
    if bad and ys:
        top = max(ys) * 1.3 if min(ys) > 0 else max(ys) + 0.1 * (max(ys) - min(ys) + 1)
        label = "diverged / invalid (pruned), drawn at the top"
        ax.plot(bad, [top] * len(bad), "x", color="grey", ms=6, label=label)
    if ys and min(ys) > 0:
        ax.set_yscale("log")
    ax.set_xlabel("trial")
    from fjm_cli.core.metric_names import METRIC_UNITS

    unit = METRIC_UNITS.get(spec.objective.text.strip())
    ax.set_ylabel(
        f"{spec.objective.text} [{unit}]" if unit else f"objective: {spec.objective.text}"
    )
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(f"Convergence: {spec.sampler}, {len(done)} trials")
    _save(fig, out / "convergence.png")
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    if len(spec.params) < 2 or len(complete) < 4:
        return
    import optuna

    try:
        imp = optuna.importance.get_param_importances(study)
    except (RuntimeError, ValueError):
        return
    fig, ax = plt.subplots(figsize=(6, 0.5 * len(imp) + 1.5))
    names = list(imp)[::-1]
    ax.barh(names, [imp[n] for n in names], color="#4c72b0")
    ax.set_xlabel("importance (fANOVA, share of the objective's variance)")
    ax.set_title(f"Parameter importance for {spec.objective.text}")
    ax.grid(alpha=0.3, axis="x")
    _save(fig, out / "importance.png")


# ------------------------------------------------------------------------------- make tune
def report(folders: list[Path], sweep: Path | None = None) -> str:
    """Markdown: per tuned controller, its file's gains against the tuned gains (and, for the
    paper's controller, the best point of a gain sweep), with ITAE, max_ss_error and
    tau_variation of each."""
    from fjm_cli.sim.simulation import simulate
    from fjm_cli.studies.sweep import read_results

    head = ["controller", "gains", "k1", "k2", "k3", "k4", "itae", "max_ss_error", "tau_variation"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def line(name: str, what: str, g: dict, m: dict) -> str:
        cells = [name, what, *(f"{g[k]:.4g}" for k in ("k1", "k2", "k3", "k4"))]
        cells += [
            "-" if m.get(k) is None else f"{m[k]:.4g}"
            for k in ("itae", "max_ss_error", "tau_variation")
        ]
        return "| " + " | ".join(cells) + " |"

    for folder in folders:
        manifest = load_yaml((folder / TUNE).read_text())
        base = manifest["base"]
        name = base["name"]
        m0 = simulate(base, record=False).metrics
        lines.append(line(name, "its file's", base["controller"]["gains"], m0))
        best = load_yaml((folder / "best.yaml").read_text())
        text = (folder / "best.yaml").read_text().splitlines()[1]
        m1 = json.loads(text.split(": ", 1)[1])
        lines.append(
            line(name, f"tuned ({manifest['tune']['sampler']})", best["controller"]["gains"], m1)
        )
        if sweep is not None and (sweep / SPEC).exists():
            sm, rows = read_results(sweep)
            kind = base["controller"].get("kind", "neural")
            net = base["controller"].get("approximator", {}).get("kind")
            mine = [
                r
                for r in rows
                if r["status"] == "ok"
                and kind == sm["base"]["controller"].get("kind", "neural")
                and r.get("controller.approximator.kind", net) == net
            ]
            if mine:
                r = min(mine, key=lambda r: r["itae"])
                g = r["controller.gains.*"]
                n = r.get("controller.adaptation.leakage")
                where = f"best of sweep {sweep.name} (k1..k4 together"
                where += f", leakage n = {n:g})" if n is not None else ")"
                lines.append(line(name, where, dict.fromkeys(("k1", "k2", "k3", "k4"), g), r))
    return "\n".join(lines) + "\n"


if __name__ == "__main__":  # make tune: python -m fjm_cli.studies.tune SWEEP_DIR TUNE_DIR...
    import sys

    sweep_dir, *tuned = sys.argv[1:]
    print(report([Path(t) for t in tuned], Path(sweep_dir)), end="")
