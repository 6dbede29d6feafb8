"""Parameter sweeps: spec parsing, expansion, parallel execution and resume.

No typer here. A sweep folder holds ``sweep.yaml`` (the base experiment and the spec) and
``results.csv`` (one row per finished point, appended durably as each point finishes, rows of
a killed run are never partial). Running the same sweep again continues it.
"""

from __future__ import annotations

import contextlib
import csv
import io
import itertools
import json
import math
import os
import traceback
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from functools import partial
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fjm_cli.core.metrics import METRIC_KEYS
from fjm_cli.io.atomic import write_text
from fjm_cli.io.config import (
    ExperimentError,
    dump_yaml,
    is_int_field,
    load_yaml,
    set_path,
    valid_keys,
    validate,
)

RESULTS, SPEC, LOCK = "results.csv", "sweep.yaml", ".fjm-lock"
MAX_POINTS = 1_000_000  # a sweep larger than this is refused before anything is expanded
STATUS_COLUMNS = ("status", "t_end", "diverged_at", "reason", *METRIC_KEYS, "error")


class SweepError(ValueError):
    """A bad sweep spec or a sweep folder that does not belong to this sweep."""


# ------------------------------------------------------------------------------------ specs
@dataclass(frozen=True)
class Param:
    """One swept dimension: a label (the path as written) and the concrete paths it sets."""

    label: str
    paths: tuple[tuple[str, ...], ...]
    values: tuple[Any, ...] = ()  # grid values
    low: float | None = None  # random range
    high: float | None = None

    @property
    def is_range(self) -> bool:
        return self.low is not None


def _expand_paths(label: str, base: dict[str, Any]) -> tuple[tuple[str, ...], ...]:
    """`a.b.c`, `a.b.*` (every field of a.b) or `p1+p2` (several paths set together)."""
    out: list[tuple[str, ...]] = []
    for part in label.split("+"):
        keys = part.strip().split(".")
        if not all(keys):
            raise SweepError(f"--param {label!r}: empty path component")
        if "*" in keys[:-1]:
            raise SweepError(f"--param {label!r}: '*' may only end a path (a.b.*)")
        if keys[-1] == "*":
            fields = valid_keys(keys[:-1], base)
            if not fields:
                raise SweepError(f"--param {label!r}: {'.'.join(keys[:-1])} is not a section")
            out += [(*keys[:-1], f) for f in fields if f != "kind"]
        else:
            out.append(tuple(keys))
    return tuple(out)


def _number(text: str, spec: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise SweepError(f"--param {spec!r}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise SweepError(f"--param {spec!r}: {text.strip()!r} is not a finite number")
    return value


def parse_param(spec: str, base: dict[str, Any]) -> Param:
    """PATH=V1,V2,...  |  PATH=START:STOP:NUM  |  PATH=LO..HI (with --random)."""
    if "=" not in spec:
        raise SweepError(f"--param {spec!r}: expected PATH=V1,V2,... or PATH=START:STOP:NUM")
    label, _, rhs = spec.partition("=")
    label, rhs = label.strip(), rhs.strip()
    if not label or not rhs:
        raise SweepError(f"--param {spec!r}: empty path or values")
    paths = _expand_paths(label, base)
    if ".." in rhs and ":" not in rhs and "," not in rhs:
        lo_s, _, hi_s = rhs.partition("..")
        lo, hi = _number(lo_s, spec), _number(hi_s, spec)
        if not lo < hi:
            raise SweepError(f"--param {spec!r}: range needs LO < HI")
        if not math.isfinite(hi - lo):
            raise SweepError(f"--param {spec!r}: the range HI - LO overflows")
        return Param(label, paths, low=lo, high=hi)
    if ":" in rhs:
        parts = rhs.split(":")
        if len(parts) != 3:
            raise SweepError(f"--param {spec!r}: expected START:STOP:NUM")
        start, stop = _number(parts[0], spec), _number(parts[1], spec)
        try:
            num = int(parts[2])
        except ValueError:
            raise SweepError(f"--param {spec!r}: NUM must be a whole number") from None
        if num < 1:
            raise SweepError(f"--param {spec!r}: NUM must be at least 1")
        if num > MAX_POINTS:
            raise SweepError(
                f"--param {spec!r}: NUM {num} exceeds the limit of {MAX_POINTS} points"
            )
        values = tuple(float(v) for v in np.linspace(start, stop, num))
        return Param(label, paths, values=values)
    values = []
    for item in rhs.split(","):
        if not item.strip():
            raise SweepError(f"--param {spec!r}: empty value in the list")
        try:
            values.append(load_yaml(item.strip()))
        except (yaml.YAMLError, RecursionError):
            raise SweepError(
                f"--param {spec!r}: {item.strip()[:40]!r} is not a valid YAML value (values are "
                "separated by commas, so a list cannot be one value; use --set for it)"
            ) from None
    if len(set(map(repr, values))) != len(values):
        raise SweepError(f"--param {spec!r}: repeated values")
    return Param(label, paths, values=tuple(values))


@dataclass(frozen=True)
class Spec:
    params: tuple[Param, ...]
    random: int | None = None
    seed: int = 0
    table: tuple[tuple[Any, ...], ...] | None = None  # given points (a campaign's draws)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "params": [
                {"path": p.label, "values": list(p.values)}
                if not p.is_range
                else {"path": p.label, "range": [p.low, p.high]}
                for p in self.params
            ],
            "random": self.random,
            "seed": self.seed,
        }
        if self.table is not None:
            out["points"] = [list(v) for v in self.table]
        return out


def parse_spec(
    specs: list[str], base: dict[str, Any], random: int | None = None, seed: int = 0
) -> Spec:
    if not specs:
        raise SweepError("a sweep needs at least one --param")
    params = tuple(parse_param(s, base) for s in specs)
    for p in params:  # the paths must exist in the schema (values are checked per point)
        probe = p.values[0] if p.values else p.low
        for keys in p.paths:
            try:
                set_path(json.loads(json.dumps(base)), list(keys), probe, "--param", p.label)
            except ExperimentError as err:
                raise SweepError(str(err).replace("--set", "--param")) from None
    labels = [p.label for p in params]
    if len(set(labels)) != len(labels):
        raise SweepError(f"--param paths repeat: {labels}")
    _check_overlaps(params)
    params = tuple(_whole_numbers(p, base) for p in params)
    if random is None and any(p.is_range for p in params):
        bad = next(p.label for p in params if p.is_range)
        raise SweepError(f"--param {bad}: a LO..HI range needs --random N")
    if random is not None and random < 1:
        raise SweepError("--random N needs N >= 1")
    n = random if random is not None else math.prod(len(p.values) for p in params)
    if n > MAX_POINTS:
        raise SweepError(
            f"the sweep has {n} points, more than the limit of {MAX_POINTS}; sweep fewer values "
            "or use --random N"
        )
    return Spec(params, random, seed)


def _check_overlaps(params: tuple[Param, ...]) -> None:
    """Refuse two --param that set the same field (or a section and a field in it): the rows
    would name values the run never used."""
    owner: dict[tuple[str, ...], str] = {}
    for p in params:
        mine: set[tuple[str, ...]] = set()
        for keys in p.paths:
            for other, label in owner.items():
                short, long_ = sorted((keys, other), key=len)
                if long_[: len(short)] == short:
                    raise SweepError(
                        f"--param {p.label!r} and --param {label!r} both set "
                        f"{'.'.join(short)}; each field may be swept by one --param only"
                    )
            if keys in mine:
                raise SweepError(f"--param {p.label!r}: sets {'.'.join(keys)} twice")
            mine.add(keys)
        owner.update(dict.fromkeys(mine, p.label))


def _whole_numbers(p: Param, base: dict[str, Any]) -> Param:
    """A parameter of whole-number fields (order, nodes, seeds) takes whole numbers only:
    ranges give ints, and a fraction is refused before any point runs."""
    ints = [is_int_field(keys, base) for keys in p.paths]
    if not any(ints):
        return p
    where = ".".join(p.paths[ints.index(True)])
    if p.is_range:
        assert p.low is not None and p.high is not None
        if p.low != int(p.low) or p.high != int(p.high):
            raise SweepError(
                f"--param {p.label!r}: {where} is a whole number; give a range of whole numbers"
            )
        return Param(p.label, p.paths, low=int(p.low), high=int(p.high))
    values = []
    for v in p.values:
        whole = isinstance(v, int) and not isinstance(v, bool)
        whole = whole or (isinstance(v, float) and math.isfinite(v) and v == int(v))
        if not whole:
            raise SweepError(f"--param {p.label!r}: {where} is a whole number; got {v!r}")
        values.append(int(v))
    if len(set(values)) != len(values):
        raise SweepError(f"--param {p.label!r}: {where} is a whole number; values repeat")
    return Param(p.label, p.paths, values=tuple(values))


class Points:
    """The points of a spec, by index, without expanding the grid: the product of the grids
    (the last parameter fastest), or ``random`` draws (uniform in each range, uniform choice in
    each list) from a generator seeded by ``seed``."""

    def __init__(self, spec: Spec) -> None:
        self.spec = spec
        self.sizes = [len(p.values) for p in spec.params]
        self._random: list[tuple[Any, ...]] | None = None

    def __len__(self) -> int:
        if self.spec.table is not None:
            return len(self.spec.table)
        return self.spec.random if self.spec.random is not None else math.prod(self.sizes)

    def __getitem__(self, i: int) -> tuple[Any, ...]:
        if not 0 <= i < len(self):
            raise IndexError(i)
        if self.spec.table is not None:
            return self.spec.table[i]
        if self.spec.random is not None:
            return self._draws()[i]
        out = []
        for p, n in zip(reversed(self.spec.params), reversed(self.sizes), strict=True):
            i, j = divmod(i, n)
            out.append(p.values[j])
        return tuple(reversed(out))

    def __iter__(self) -> Iterator[tuple[Any, ...]]:
        if self.spec.table is not None:
            return iter(self.spec.table)
        if self.spec.random is not None:
            return iter(self._draws())
        return itertools.product(*(p.values for p in self.spec.params))

    def _draws(self) -> list[tuple[Any, ...]]:
        if self._random is None:
            rng = np.random.default_rng(self.spec.seed)
            points = []
            for _ in range(self.spec.random or 0):
                point = []
                for p in self.spec.params:
                    if p.is_range and isinstance(p.low, int):
                        point.append(int(rng.integers(p.low, int(p.high) + 1)))
                    elif p.is_range:
                        point.append(float(rng.uniform(p.low, p.high)))
                    else:
                        point.append(p.values[int(rng.integers(len(p.values)))])
                points.append(tuple(point))
            self._random = points
        return self._random


def expand(spec: Spec) -> list[tuple[Any, ...]]:
    """Every point of ``spec`` as a list (see ``Points`` for the lazy form)."""
    return list(Points(spec))


# ----------------------------------------------------------------------------- one point
def point_experiment(base: dict[str, Any], spec: Spec, values: tuple[Any, ...], source: str):
    data = json.loads(json.dumps(base))
    for p, v in zip(spec.params, values, strict=True):
        for keys in p.paths:
            set_path(data, list(keys), v, source, f"{p.label}={v}")
    where = ", ".join(f"{p.label}={v}" for p, v in zip(spec.params, values, strict=True))
    return validate(data, f"{source} [{where}]")


def run_point(
    base: dict[str, Any],
    spec: Spec,
    index: int,
    values: tuple[Any, ...],
    source: str,
    trace_dir: str | None,
) -> dict[str, Any]:
    """Compute one point; never raises. Returns its row (without the swept columns)."""
    from fjm_cli.sim.simulation import simulate

    log = os.environ.get("FJM_SWEEP_LOG")
    if log:  # audit trail of computed points (used by the resume test)
        with open(log, "a") as fh:
            fh.write(f"{index}\n")
    row: dict[str, Any] = dict.fromkeys(STATUS_COLUMNS)
    try:
        exp = point_experiment(base, spec, values, source)
        if trace_dir is None:
            result = simulate(exp, record=False)
        else:
            from fjm_cli.studies.runs import simulate_to_trace

            result = simulate_to_trace(exp, Path(trace_dir) / f"point-{index:05d}.h5")
        row.update(result.metrics)
    except ExperimentError as err:
        row.update(status="error", error=str(err).replace("\n", " | "))
    except Exception as err:  # an isolated failure must not take the sweep down
        tb = traceback.format_exception_only(type(err), err)[-1].strip()
        row.update(status="error", error=tb)
    return row


def run_points(
    base: dict[str, Any],
    spec: Spec,
    indices: list[int],
    values: list[tuple[Any, ...]],
    source: str,
) -> list[dict[str, Any]]:
    """Compute a batch of points (``fjm_cli.sim.batch``: those sharing the batched loop's
    structure in one vectorised loop, the others one by one); never raises. Returns their rows."""
    from fjm_cli.sim.batch import run_many

    if len(indices) == 1:  # one point: the scalar loop, as before batches
        return [run_point(base, spec, indices[0], values[0], source, None)]
    log = os.environ.get("FJM_SWEEP_LOG")
    if log:
        with open(log, "a") as fh:
            fh.write("".join(f"{i}\n" for i in indices))
    rows: list[dict[str, Any]] = [dict.fromkeys(STATUS_COLUMNS) for _ in indices]
    exps, where = [], []
    for n, v in enumerate(values):
        try:
            exps.append(point_experiment(base, spec, v, source))
            where.append(n)
        except ExperimentError as err:
            rows[n].update(status="error", error=str(err).replace("\n", " | "))
    try:
        for n, m in zip(where, run_many(exps), strict=True):  # one batch, up to MAX_LANES
            rows[n].update(m)
    except Exception:  # isolate the failure: point by point, each with its own error
        for n in where:
            rows[n] = run_point(base, spec, indices[n], values[n], source, None)
    return rows


def batch_size(n_todo: int, workers: int) -> int:
    """Points per unit of work: up to batch.MAX_BATCH, but at least two units per worker."""
    from fjm_cli.sim.batch import MAX_BATCH

    return max(1, min(MAX_BATCH, n_todo // (2 * max(1, workers))))


def _batches(todo: Iterator[tuple[int, tuple]], size: int) -> Iterator[tuple[list, list]]:
    while True:
        chunk = list(itertools.islice(todo, size))
        if not chunk:
            return
        yield [i for i, _ in chunk], [v for _, v in chunk]


# ---------------------------------------------------------------------------- the folder
def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


@dataclass
class SweepFolder:
    folder: Path
    spec: Spec
    base: dict[str, Any]
    source: str
    header: list[str] = field(init=False)
    dropped: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        self.header = ["point", *(p.label for p in self.spec.params), *STATUS_COLUMNS]

    @property
    def results(self) -> Path:
        return self.folder / RESULTS

    def manifest(self) -> dict[str, Any]:
        return {"base": self.base, "source": self.source, "spec": self.spec.to_dict()}

    def lock(self) -> None:
        """Take the folder's lock (released when the process ends), or refuse at once."""
        import fcntl

        self.folder.mkdir(parents=True, exist_ok=True)
        self._lock_fd = os.open(self.folder / LOCK, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(self._lock_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self._lock_fd)
            self._lock_fd = None
            raise SweepError(
                f"{self.folder}: another fjm sweep is writing into this folder; wait for it "
                "to finish, or choose another --out"
            ) from None

    def unlock(self) -> None:
        fd = getattr(self, "_lock_fd", None)
        if fd is not None:
            os.close(fd)
            self._lock_fd = None

    def prepare(self, points: Points) -> dict[int, dict[str, str]]:
        """Create or check the folder; return the finished rows by point index that match the
        spec (``self.dropped`` counts those that did not)."""
        from fjm_cli.io.atomic import MANIFEST, check_target, clean_start, write_manifest

        check_target(self.folder)
        spec_file = self.folder / SPEC
        if self.folder.exists() and not self.folder.is_dir():
            raise SweepError(f"{self.folder}: exists and is not a folder")
        if spec_file.exists():
            old = read_manifest(self.folder)
            mine = self.manifest()
            for key in ("base", "spec"):
                if json.dumps(old.get(key), sort_keys=True) != json.dumps(
                    mine[key], sort_keys=True
                ):
                    what = "base experiment" if key == "base" else "sweep spec"
                    raise SweepError(
                        f"{self.folder}: holds a sweep with a different {what}; "
                        "choose another --out (or delete the folder to start over)"
                    )
            self.lock()
        else:
            clean_start(self.folder, (MANIFEST, SPEC))  # a sweep killed while it made it
            if self.folder.is_dir() and any(
                f.name not in {LOCK, MANIFEST} for f in self.folder.iterdir()
            ):
                raise SweepError(f"{self.folder}: not empty and not a sweep folder")
            self.lock()
            from fjm_cli.io.provenance import provenance

            write_manifest(self.folder, "sweep")
            write_text(spec_file, dump_yaml({**self.manifest(), "provenance": provenance()}))
        return self._load_rows(points)

    def _load_rows(self, points: Points | None = None) -> dict[int, dict[str, str]]:
        if not self.results.exists():
            write_text(self.results, ",".join(self.header) + "\n")
            return {}
        raw = self.results.read_bytes()
        complete = raw[: raw.rfind(b"\n") + 1] if b"\n" in raw else b""
        try:
            reader = csv.DictReader(io.StringIO(complete.decode()))
            fieldnames = reader.fieldnames
            found = list(reader)
        except (UnicodeDecodeError, csv.Error) as err:
            raise SweepError(f"{self.results}: not a readable results table ({err})") from None
        if fieldnames != self.header:
            raise SweepError(f"{self.results}: columns do not match this sweep")
        rows: dict[int, dict[str, str]] = {}
        for row in found:
            i = self._valid_index(row, points)
            if i is not None and i not in rows:
                rows[i] = row
        self.dropped = len(found) - len(rows)
        if self.dropped or len(complete) != len(raw):  # drop partial or foreign rows on disk too
            self._rewrite(rows)
        return rows

    def _valid_index(self, row: dict[str, Any], points: Points | None) -> int | None:
        """The row's point index if the row is a complete result of this spec's point."""
        if None in row or any(v is None for v in row.values()):
            return None  # too many or too few cells
        try:
            i = int(row["point"])
        except ValueError:
            return None
        if points is not None:
            if not 0 <= i < len(points):
                return None
            values = points[i]
            if any(row[p.label] != _cell(v) for p, v in zip(self.spec.params, values, strict=True)):
                return None
        status = row["status"]
        if status == "ok":
            needed = ("t_end", *METRIC_KEYS)
        elif status == "diverged":
            needed = ("t_end", "diverged_at")
        elif status == "error":
            needed = ("error",)
        else:
            return None
        for c in needed:
            if not row[c]:
                return None
            if c != "error":
                try:
                    float(row[c])
                except ValueError:
                    return None
        return i

    def _rewrite(self, rows: dict[int, dict[str, str]]) -> None:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=self.header, lineterminator="\n")
        w.writeheader()
        for i in sorted(rows):
            w.writerow(rows[i])
        write_text(self.results, buf.getvalue())

    def append(self, index: int, values: tuple[Any, ...], row: dict[str, Any]) -> None:
        """Append one row with a single write, then fsync: a row is whole or absent."""
        self.append_many([(index, values, row)])

    def append_many(self, rows: list[tuple[int, tuple[Any, ...], dict[str, Any]]]) -> None:
        """Append the rows of a unit of work with one write and one fsync (a row cut by a
        crash is dropped and recomputed on resume, like any row that fails the checks)."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        for index, values, row in rows:
            w.writerow(
                [index, *(_cell(v) for v in values), *(_cell(row.get(c)) for c in STATUS_COLUMNS)]
            )
        fd = os.open(self.results, os.O_WRONLY | os.O_APPEND)
        try:
            os.write(fd, buf.getvalue().encode())
            os.fsync(fd)
        finally:
            os.close(fd)

    def finalize(self, points: Points) -> None:
        """Rewrite results.csv sorted by point (atomically) once every point is done."""
        self._rewrite(self._load_rows(points))


# ------------------------------------------------------------------------------ execution
@dataclass
class Progress:
    done: int = 0
    total: int = 0
    diverged: int = 0
    errors: int = 0
    skipped: int = 0
    dropped: int = 0  # rows of results.csv that did not match the spec, recomputed


def _exit_with_parent(parent: int, period: float = 0.5) -> None:
    """A worker's watchdog: exit at once when the parent process is gone (killed)."""
    import threading
    import time

    def watch() -> None:
        while True:
            time.sleep(period)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, daemon=True, name="fjm-parent-watchdog").start()


def _warm_up(parent: int | None = None) -> None:
    """In a pool worker: exit with the parent, and import numba and the loops' modules. The
    first unit loads (or compiles) the loop it needs: a warm-up run of the default experiment
    had made a chain sweep's workers load, or on an empty cache compile, the single link's
    neural loop, which they never ran."""
    import fjm_cli.sim.simulation  # noqa: F401
    from fjm_cli.sim import notice

    notice.ENABLED = False  # the parent speaks for its workers
    if parent is not None:
        _exit_with_parent(parent)


def run_sweep(
    base_path: str | Path,
    specs: list[str],
    out: Path,
    overrides: list[str] | None = None,
    jobs: int | None = None,
    random: int | None = None,
    seed: int = 0,
    save_traces: bool = False,
    executor: str = "local",
    scheduler: str | None = None,
    on_progress: Callable[[Progress], None] | None = None,
    overlays: list[str | Path] | None = None,
    batch: int | None = None,
    spec: Spec | None = None,
) -> tuple[SweepFolder, Progress]:
    """Run (or continue) a sweep into ``out``: the grid or random points of ``specs``, or the
    given points of ``spec`` (a campaign's draws)."""
    from fjm_cli.io.config import apply_overrides, read_with_overlays
    from fjm_cli.sim import notice

    source = " + ".join([str(base_path), *map(str, overlays or [])])
    raw = apply_overrides(read_with_overlays(base_path, overlays), overrides or [], source)
    exp = validate(raw, source)
    base = exp.to_dict()
    spec = spec or parse_spec(specs, base, random, seed)
    if jobs is not None and jobs < 1:
        raise SweepError(f"--jobs {jobs}: needs at least 1 worker")
    points = Points(spec)
    sf = SweepFolder(Path(out), spec, base, source)
    try:
        done = sf.prepare(points)
        todo = ((i, v) for i, v in enumerate(points) if i not in done)
        n_todo = len(points) - len(done)
        prog = Progress(total=len(points), skipped=len(done), done=len(done), dropped=sf.dropped)
        prog.diverged = sum(r["status"] == "diverged" for r in done.values())
        prog.errors = sum(r["status"] == "error" for r in done.values())
        trace_dir = str(sf.folder / "traces") if save_traces else None
        if trace_dir:
            Path(trace_dir).mkdir(exist_ok=True)

        def record_many(items: list[tuple[int, tuple[Any, ...], dict[str, Any]]]) -> None:
            sf.append_many(items)
            for _, _, row in items:
                prog.done += 1
                prog.diverged += row["status"] == "diverged"
                prog.errors += row["status"] == "error"
            if on_progress:
                on_progress(prog)

        def record(i: int, values: tuple[Any, ...], row: dict[str, Any]) -> None:
            record_many([(i, values, row)])

        if on_progress:
            on_progress(prog)
        workers = min(jobs or os.cpu_count() or 1, os.cpu_count() or 1)
        if trace_dir is None:
            # a batch of points as a picklable call of (indices, values), for every executor
            task = partial(run_points, base, spec, source=source)
            size = batch or batch_size(n_todo, workers)
            units: Iterator = _batches(iter(todo), size)
            if n_todo:
                notice.announce(exp, batched=size > 1)

            def record_unit(ii: list[int], vv: list[tuple], rows: list[dict[str, Any]]) -> None:
                record_many(list(zip(ii, vv, rows, strict=True)))
        else:  # a trace per point: one point per unit
            task = partial(run_point, base, spec, source=source, trace_dir=trace_dir)
            units, record_unit = todo, record
            if n_todo:
                notice.announce(exp, batched=False)
        if executor == "dask":
            _run_dask(units, task, scheduler, record_unit)
        elif workers == 1 or n_todo <= 1:
            for i, v in units:
                record_unit(i, v, task(i, v))
        else:
            _run_pool(units, task, workers, record_unit)
        sf.finalize(points)
        return sf, prog
    finally:
        sf.unlock()


class RestartingPool:
    """A process pool that starts afresh when a worker dies (killed, out of memory): the
    futures in flight then fail with BrokenProcessPool, and the next submit gets a new pool."""

    def __init__(self, jobs: int) -> None:
        self.jobs = jobs
        self.pool: ProcessPoolExecutor | None = None

    def _fresh(self) -> ProcessPoolExecutor:
        if self.pool is not None:
            self.pool.shutdown(wait=False, cancel_futures=True)
        self.pool = ProcessPoolExecutor(
            max_workers=self.jobs,
            mp_context=get_context("spawn"),
            initializer=_warm_up,
            initargs=(os.getpid(),),
        )
        return self.pool

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        pool = self.pool or self._fresh()
        try:
            return pool.submit(fn, *args)
        except BrokenProcessPool:
            return self._fresh().submit(fn, *args)

    def unstick(self) -> bool:
        """After STALL seconds without a finished unit: if one of the pool's workers has died
        and the executor has not noticed (its manager thread can block for good reading a
        result that the dead worker left half-written), kill the pool's workers and close
        the parent's end of the result pipe. The manager then reads EOF and fails the
        futures in flight with BrokenProcessPool, which runs them again on a fresh pool, and
        its thread ends (the interpreter joins it at exit). True if it did so. Uses the
        executor's private ``_processes`` and ``_result_queue`` (CPython 3.9-3.13)."""
        procs = list((getattr(self.pool, "_processes", None) or {}).values())
        if not any(p.exitcode is not None for p in procs):
            return False
        _kill_workers(procs, getattr(self.pool, "_result_queue", None))
        return True

    def shutdown(self, wait: bool = True) -> None:
        """End the pool. With ``wait`` (all work done), its manager thread gets SHUTDOWN_GRACE
        seconds to end the workers; a worker that never takes its sentinel (seen once in
        CI after a kill -9 of its sibling, on CPython 3.11.7: the end of the sweep hung in
        the manager's join) is then killed, as ``unstick`` does, so a sweep never hangs
        at its end. Uses the executor's private ``_executor_manager_thread``."""
        pool, self.pool = self.pool, None
        if pool is None:
            return
        thread = getattr(pool, "_executor_manager_thread", None)
        procs = list((getattr(pool, "_processes", None) or {}).values())
        results = getattr(pool, "_result_queue", None)
        pool.shutdown(wait=False, cancel_futures=not wait)
        if wait and thread is not None:
            thread.join(SHUTDOWN_GRACE)
            if thread.is_alive():
                _kill_workers(procs, results)
                thread.join(SHUTDOWN_GRACE)
            with contextlib.suppress(Exception):
                results.close()  # as shutdown(wait=True) does

    def __enter__(self) -> RestartingPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown(wait=exc[0] is None)


LOST = "the worker process died while computing this point (killed?), twice"
STALL = 30.0  # [s] without a finished unit before the pool is checked for a dead worker
SHUTDOWN_GRACE = 60.0  # [s] for the workers to end once every unit is done


def _kill_workers(procs: list[Any], results: Any) -> None:
    """Kill a pool's worker processes and close the parent's end of its result pipe: its
    manager thread then reads EOF, or returns from joining them, and ends."""
    for p in procs:
        with contextlib.suppress(Exception):
            p.kill()
    with contextlib.suppress(Exception):
        results._writer.close()


def lost_rows(index: Any, reason: str = LOST) -> Any:
    """The error row(s) of a unit of work whose worker died: one row, or one per index."""
    row = {**dict.fromkeys(STATUS_COLUMNS), "status": "error", "error": reason}
    return [dict(row) for _ in index] if isinstance(index, list) else row


def _run_pool(todo, task, jobs, record) -> None:
    """Run the units on a pool of ``jobs`` processes. A unit whose worker died is run again
    once on a fresh pool; if it dies again, its points are recorded as errors."""
    with RestartingPool(jobs) as pool:
        pending: dict[Future, tuple[Any, tuple, int]] = {}
        queue: Iterator[tuple[Any, tuple]] = iter(todo)
        try:
            # keep a bounded window in flight so an interrupt loses little work
            for i, v in itertools.islice(queue, 2 * jobs):
                pending[pool.submit(task, i, v)] = (i, v, 0)
            while pending:
                finished, _ = wait(pending, timeout=STALL, return_when=FIRST_COMPLETED)
                if not finished:
                    pool.unstick()
                    continue
                for fut in finished:
                    i, v, tries = pending.pop(fut)
                    try:
                        rows = fut.result()
                    except BrokenProcessPool:
                        if tries == 0:
                            pending[pool.submit(task, i, v)] = (i, v, 1)
                            continue
                        rows = lost_rows(i)
                    record(i, v, rows)
                    for j, w in itertools.islice(queue, 1):
                        pending[pool.submit(task, j, w)] = (j, w, 0)
        except BaseException:
            for fut in pending:
                fut.cancel()
            pool.shutdown(wait=False)
            raise


@contextlib.contextmanager
def dask_client(scheduler: str | None) -> Iterator[Any]:
    """A dask.distributed Client on ``scheduler``, or a SweepError saying what is missing."""
    from fjm_cli.io.extras import MissingExtraError, need

    try:
        Client = need("distributed", "dask", "--executor dask").Client
    except MissingExtraError as err:
        raise SweepError(str(err)) from None
    if not scheduler:
        raise SweepError("--executor dask needs --scheduler ADDRESS (e.g. tcp://host:8786)")
    with Client(scheduler, timeout="30s") as client:
        yield client


def _run_dask(todo, task, scheduler, record) -> None:
    from distributed import as_completed

    with dask_client(scheduler) as client:
        futures = {}
        for i, v in todo:
            fut = client.submit(task, i, v, pure=False)
            futures[fut] = (i, v)
        for fut in as_completed(futures):
            i, v = futures[fut]
            record(i, v, fut.result())


def read_manifest(folder: Path) -> dict[str, Any]:
    """sweep.yaml of a sweep folder, or a SweepError that says it is unreadable."""
    from fjm_cli.io.config import parse_yaml_file

    try:
        data = parse_yaml_file(folder / SPEC, "sweep manifest")
    except ExperimentError as err:
        raise SweepError(f"{err}; the sweep folder is damaged") from None
    ok = isinstance(data, dict) and isinstance(data.get("spec"), dict)
    ok = ok and isinstance(data["spec"].get("params"), list)
    ok = ok and all(isinstance(p, dict) and "path" in p for p in data["spec"]["params"])
    if not ok:
        raise SweepError(f"{folder / SPEC}: not a sweep manifest (no spec.params); damaged?")
    return data


def read_results(folder: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The manifest and the rows of a sweep folder, numbers parsed."""
    manifest = read_manifest(folder)
    rows = []
    with open(folder / RESULTS, newline="") as fh:
        for row in csv.DictReader(fh):
            parsed: dict[str, Any] = {}
            for k, v in row.items():
                if k in ("status", "error"):
                    parsed[k] = v or None
                elif v == "":
                    parsed[k] = None
                else:
                    try:
                        parsed[k] = float(v)
                    except ValueError:
                        parsed[k] = v
            rows.append(parsed)
    return manifest, rows
