"""Shared option types, exit codes, error reporting and progress for the subcommands."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress
    from rich.table import Table
    from rich.text import Text

from fjm_cli.io.atomic import OutputDirError
from fjm_cli.io.yamlio import ExperimentError

EXIT_OK, EXIT_DIVERGED, EXIT_INVALID, EXIT_GATE, EXIT_ENVIRONMENT = 0, 1, 2, 3, 4
# units of the metrics.json keys beside the metrics: times, and the step metrics of moves
EXTRA_UNITS = {"t_end": "s", "diverged_at": "s", "overshoot": "%", "rise_time": "s",
               "settling_time": "s"}  # fmt: skip


# No markup: messages hold paths, field lists and install hints with brackets ("[tune]"),
# which rich would take as markup and drop. Colour goes through ``labelled`` instead.
class _LazyConsole:
    """A rich Console made on first use: rich takes some 20 ms to import, which a quiet
    ``fjm run -q`` (or one whose only output is a file) never needs."""

    def __init__(self, **options: Any) -> None:
        self._options = options
        self._console: Console | None = None

    @property
    def console(self) -> Console:
        if self._console is None:
            from rich.console import Console

            self._console = Console(**self._options)
        return self._console

    def __getattr__(self, name: str) -> Any:
        return getattr(self.console, name)


out_console: Console = _LazyConsole(markup=False)  # type: ignore[assignment]
err_console: Console = _LazyConsole(stderr=True, soft_wrap=True, markup=False)  # type: ignore[assignment]


def labelled(label: str, style: str, message: str) -> Text:
    """``label`` in ``style``, then ``message`` as it is (never read as markup)."""
    from rich.text import Text

    return Text.assemble((label, style), " ", message)


SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        "-s",
        metavar="PATH=VALUE",
        help="Override a field by its dotted path, the value read as YAML, e.g. "
        "--set controller.gains.k1=2.0 or --set controller.approximator.kind=rbf. Repeatable.",
    ),
]
OverlayOption = Annotated[
    list[Path] | None,
    typer.Option(
        "--overlay",
        metavar="FILE",
        help="Merge a YAML fragment over the experiment before --set, e.g. a scenario from "
        "configs/scenarios/ (its uncertainty: section). Repeatable.",
    ),
]
OutOption = Annotated[
    Path | None, typer.Option("--out", "-o", help="Output folder.", file_okay=False)
]
ForceOption = Annotated[
    bool, typer.Option("--force", "-f", help="Replace a non-empty output folder.")
]
ExecutorOption = Annotated[
    str, typer.Option(help="local (a process pool) or dask (a dask.distributed cluster).")
]
SchedulerOption = Annotated[
    str | None, typer.Option(help="Dask scheduler address, e.g. tcp://10.0.0.1:8786.")
]
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="Print nothing but errors.")]
JsonOption = Annotated[
    bool,
    typer.Option(
        "--json", help="Print the result (metrics and output folder) as one JSON document."
    ),
]


def print_json(doc: dict[str, Any]) -> None:
    from fjm_cli.io.atomic import json_text

    typer.echo(json_text(doc), nl=False)


FormatOption = Annotated[
    str, typer.Option("--format", help="Figure format: png or pdf.", case_sensitive=False)
]


def fail(message: str, code: int = EXIT_INVALID) -> typer.Exit:
    err_console.print(labelled("error:", "bold red", message), highlight=False, soft_wrap=True)
    return typer.Exit(code)


EXIT_INTERRUPTED = 130


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C: the same clean-up, exit 128 + 15."""


_TERMINATED = False


def _in_finalizer(frame: Any) -> bool:
    """Whether the signal landed in a __del__ or a weakref callback, where Python would print
    "Exception ignored" and drop a raised exception."""
    while frame is not None:
        code = frame.f_code
        if code.co_name == "__del__" or code.co_filename.endswith("weakref.py"):
            return True
        frame = frame.f_back
    return False


def _on_sigterm(signum: int, frame: Any) -> None:
    # A raise is lost in a __del__ or weakref callback, so there the flag alone is set; it is
    # checked at every progress update.
    global _TERMINATED
    _TERMINATED = True  # stays set: a raise that Python swallowed is raised again at a check
    if not _in_finalizer(frame):
        raise Terminated()


def check_terminated() -> None:
    """Raise Terminated if a SIGTERM arrived whose exception Python swallowed."""
    if _TERMINATED:
        raise Terminated()


def handle_sigterm() -> None:
    """Treat SIGTERM like Ctrl-C (staging folders removed, sweeps resumable)."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _on_sigterm)


def freeze_at_exit() -> None:
    """Freeze what is alive when the command ends (``gc.freeze``), so that the interpreter's
    last collections at exit skip it: numba's object graph made the exit of a warm `fjm run`
    take 0.4-0.6 s (docs/speed.md). Only the CLI's process: its memory goes with it."""
    import atexit
    import gc

    atexit.unregister(gc.freeze)  # once, however many commands one process runs (tests)
    atexit.register(gc.freeze)


def environment_message(err: OSError) -> str:
    """One line for an OS failure: the file, then the reason."""
    reason = err.strerror or str(err) or type(err).__name__
    name = err.filename
    return f"{name}: {reason}" if name else reason


@contextmanager
def invalid_input_exits(on_interrupt: str = "") -> Iterator[None]:
    """Turn the core's input errors into a clear message and exit code 2, failures of the
    environment (permission, disk full, unreadable file) into exit 4, Ctrl-C into 130 and
    SIGTERM into 143."""
    try:
        yield
    except (ExperimentError, OutputDirError, ValueError) as err:
        raise fail(str(err)) from None
    except OSError as err:
        raise fail(environment_message(err), EXIT_ENVIRONMENT) from None
    except KeyboardInterrupt as err:
        code = 143 if isinstance(err, Terminated) else EXIT_INTERRUPTED
        what = "terminated" if code == 143 else "interrupted"
        raise fail(f"{what}{'; ' + on_interrupt if on_interrupt else ''}", code) from None


def checked_jobs(jobs: int | None, executor: str = "local") -> int | None:
    """--jobs: at least 1 (exit 2 before anything is written), at most the cores of a local
    pool (capped with a warning)."""
    if jobs is not None and jobs < 1:
        raise fail(f"--jobs {jobs}: needs at least 1 worker")
    cores = os.cpu_count() or 1
    if jobs is not None and jobs > cores and executor == "local":
        err_console.print(
            labelled("warning:", "yellow", f"--jobs {jobs} is more than the {cores} cores; "
                     f"using {cores}"),
            highlight=False,
        )  # fmt: skip
        return cores
    return jobs


def check_format(fmt: str) -> str:
    fmt = fmt.lower()
    if fmt not in {"png", "pdf"}:
        raise fail(f"--format {fmt!r}: expected png or pdf")
    return fmt


def interactive() -> bool:
    """A progress bar only on a terminal, and never under CI."""
    return sys.stderr.isatty() and not os.environ.get("CI")


class LazyProgress:
    """A rich progress bar that appears only once the work has taken more than ``delay`` s."""

    def __init__(self, description: str, delay: float = 1.0, extra: str = "") -> None:
        self.description = description
        self.delay = delay
        self.start = time.monotonic()
        self.enabled = interactive()
        self.progress: Progress | None = None
        self.task: Any = None
        self.extra = extra

    def _ensure(self, total: int) -> None:
        if self.progress is None and self.enabled and time.monotonic() - self.start > self.delay:
            from rich.progress import (
                BarColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self.progress = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                TextColumn("{task.completed}/{task.total}"),
                TextColumn("{task.fields[extra]}"),
                TimeElapsedColumn(),
                TimeRemainingColumn(),
                console=err_console.console,  # type: ignore[attr-defined]
                transient=True,
            )
            self.progress.start()
            self.task = self.progress.add_task(self.description, total=total, extra=self.extra)

    def update(self, done: int, total: int, extra: str | None = None) -> None:
        check_terminated()
        self._ensure(total)
        if self.progress is not None:
            fields = {} if extra is None else {"extra": extra}
            self.progress.update(self.task, completed=done, total=total, **fields)

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()
            self.progress = None

    def __enter__(self) -> LazyProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def step_progress(bar: LazyProgress) -> Callable[[int, int], None]:
    return lambda done, total: bar.update(done, total)


def metrics_table(metrics: dict[str, Any], title: str) -> Table:
    from rich.table import Table

    from fjm_cli.core.metrics import METRIC_UNITS

    def fmt(v: Any) -> str:
        return "-" if v is None else (f"{v:.6g}" if isinstance(v, float) else str(v))

    per = metrics.get("per_joint") or {}
    n = len(next(iter(per.values()))) if per else 0
    t = Table(title=title, show_header=True, header_style="bold")
    t.add_column("metric")
    t.add_column("value" if not n else "worst joint", justify="right")
    for j in range(n):
        t.add_column(f"joint {j}", justify="right")
    t.add_column("unit")
    for k, v in metrics.items():
        if k == "per_joint":
            continue
        joints = [fmt(x) for x in per[k]] if k in per else [""] * n
        unit = METRIC_UNITS.get(k, EXTRA_UNITS.get(k, ""))
        t.add_row(k, fmt(v), *joints, unit)
    return t


def required(name: str, *args: str, command: str | None = None):
    """Refuse a missing positional argument with one line: typer < 0.2x with click >= 8.2
    lets one through as None."""
    import functools

    def deco(fn):
        @functools.wraps(fn)
        def wrapper(**kwargs):
            for arg in (name, *args):
                if kwargs.get(arg) in (None, [], ()):
                    cmd = command or fn.__name__.rstrip("_")
                    typer.echo(
                        f"error: fjm {cmd}: Missing argument '{arg.upper()}'. "
                        f"(see fjm {cmd} --help)",
                        err=True,
                    )
                    raise typer.Exit(2)
            return fn(**kwargs)

        return wrapper

    return deco
