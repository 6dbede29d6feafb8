"""Controller plugins: a user's controller in one Python file, compiled into the loop like the
built-in kinds.

A plugin file declares

- ``PARAMS``: ``{name: Param(default, unit=..., low=..., high=..., doc=...)}`` (a bare number
  is a Param with that default); a whole-number default makes a whole-number parameter;
- ``STATE_SIZE`` (default 0): the length n of the controller's own state w, integrated by the
  same RK4 step as the plant; ``INITIAL_STATE`` (default zeros) its value at t = 0;
- ``SIGNALS`` (default none): ``(name, unit)`` pairs recorded in the trace;

and numba-compilable functions of the parameters ``p`` (a NamedTuple: ``p.kp``), the nominal
plant ``plant`` (the experiment's plant section: ``plant.link_inertia``, ``motor_inertia``,
``mass``, ``com_distance``, ``gravity``, ``stiffness``), the measured state ``x`` = [q_l, dq_l,
q_r, dq_r], the reference ``r`` = (q_ld, dq_ld, d2, d3, d4), the time ``t`` and the state w:

- ``torque(p, plant, x, r, t, w) -> float``: the commanded motor torque [N m];
- ``state_rate(p, plant, x, r, t, w, dw)``: writes dw/dt into ``dw`` (needed when n > 0);
- ``signals(p, plant, x, r, t, w, out)``: writes the SIGNALS into ``out`` (needed with SIGNALS).

Nothing in them may allocate (no np.zeros, no lists): they run inside the compiled loop. The
experiment names the file: ``controller: {kind: plugin, module: my_law.py, params: {kp: 40}}``,
the path relative to the experiment file. ``fjm init controller NAME`` writes a template.
"""

from __future__ import annotations

import hashlib
import inspect
import math
import re
import stat
import sys
import types
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

MAX_SOURCE_BYTES = 1 << 20
SIGNATURES = {
    "torque": ("p", "plant", "x", "r", "t", "w"),
    "state_rate": ("p", "plant", "x", "r", "t", "w", "dw"),
    "signals": ("p", "plant", "x", "r", "t", "w", "out"),
}
MAX_STATE = 10_000
_SENTINEL = -7.25e307  # what a checked output holds where the plugin wrote nothing


class PluginError(ValueError):
    """A plugin that cannot be used; the message names the file (and line) and the reason."""


@dataclass(frozen=True)
class Param:
    """A declared parameter: its default, unit, bounds and meaning."""

    default: float | int
    unit: str = ""
    low: float | None = None
    high: float | None = None
    doc: str = ""

    @property
    def integer(self) -> bool:
        return isinstance(self.default, int) and not isinstance(self.default, bool)


@dataclass(frozen=True)
class Plugin:
    path: Path
    sha256: str
    params: dict[str, Param]
    state_size: int
    signals: tuple[tuple[str, str], ...]
    initial_state: tuple[float, ...]
    torque: Any  # the user's functions, compiled by numba
    state_rate: Any
    signal_fn: Any
    params_cls: type
    ctl_cls: type

    def param_values(self, given: dict[str, Any], where: str = "controller.params") -> dict:
        """The parameters with defaults filled in; unknown names, wrong types and values out
        of bounds are a PluginError."""
        unknown = sorted(set(given) - set(self.params))
        if unknown:
            have = ", ".join(self.params) or "none"
            raise PluginError(
                f"{where}.{unknown[0]}: not a parameter of {self.path.name} (it declares {have})"
            )
        out: dict[str, Any] = {}
        for name, spec in self.params.items():
            v = given.get(name, spec.default)
            number = isinstance(v, int | float) and not isinstance(v, bool)
            if not number or (isinstance(v, float) and not math.isfinite(v)):
                raise PluginError(f"{where}.{name}: expected a finite number, got {v!r:.40}")
            if spec.integer:
                if isinstance(v, float) and v != int(v):
                    raise PluginError(f"{where}.{name}: a whole number, got {v!r}")
                v = int(v)
                if not -(2**62) < v < 2**62:
                    raise PluginError(f"{where}.{name}: {v} is out of range")
            else:
                v = float(v)
            if spec.low is not None and v < spec.low:
                raise PluginError(f"{where}.{name}: {v} is below its lower bound {spec.low}")
            if spec.high is not None and v > spec.high:
                raise PluginError(f"{where}.{name}: {v} is above its upper bound {spec.high}")
            out[name] = v
        return out

    def build(self, params: dict[str, Any], plant: Any) -> tuple[NamedTuple, np.ndarray]:
        """The controller part for the loop and its initial state."""
        p = self.params_cls(**self.param_values(params))
        return self.ctl_cls(p, plant), np.array(self.initial_state, dtype=np.float64)


# ----------------------------------------------------------------------------- loading
_LOADED: dict[tuple[str, str], Plugin] = {}


def source_of(path: Path) -> bytes:
    """The plugin file's bytes (a regular file of at most 1 MiB)."""
    try:
        st = path.stat()
    except FileNotFoundError:
        raise PluginError(f"{path}: no such plugin file") from None
    if not stat.S_ISREG(st.st_mode):
        raise PluginError(f"{path}: not a regular file; a plugin is a Python file")
    with open(path, "rb") as fh:
        raw = fh.read(MAX_SOURCE_BYTES + 1)
    if len(raw) > MAX_SOURCE_BYTES:
        raise PluginError(f"{path}: more than {MAX_SOURCE_BYTES} bytes; not a plugin")
    return raw


def load(path: str | Path) -> Plugin:
    """The plugin in ``path`` (an absolute path), checked and compiled; loaded once per
    process and source."""
    path = Path(path)
    raw = source_of(path)
    digest = hashlib.sha256(raw).hexdigest()
    key = (str(path), digest)
    if key not in _LOADED:
        _LOADED[key] = _load(path, raw, digest)
    return _LOADED[key]


def _line_of(err: BaseException, path: Path) -> int | None:
    tb = err.__traceback__
    line = None
    while tb is not None:
        if Path(tb.tb_frame.f_code.co_filename) == path:
            line = tb.tb_lineno
        tb = tb.tb_next
    return line


def _where(path: Path, line: int | None) -> str:
    return f"{path}, line {line}" if line else str(path)


def _load(path: Path, raw: bytes, digest: str) -> Plugin:
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise PluginError(f"{path}: not UTF-8 text; a plugin is a Python file") from None
    try:
        code = compile(text, str(path), "exec")
    except SyntaxError as err:
        raise PluginError(f"{_where(path, err.lineno)}: syntax error: {err.msg}") from None
    stem = re.sub(r"\W", "_", path.stem) or "plugin"
    module = types.ModuleType(f"fjm_plugin_{stem}_{digest[:12]}")
    module.__file__ = str(path)
    sys.modules[module.__name__] = module  # numba and pickling look functions up by module
    try:
        exec(code, module.__dict__)
    except (Exception, SystemExit) as err:  # a plugin's exit() must not end fjm
        line = _line_of(err, path)
        reason = f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
        raise PluginError(f"{_where(path, line)}: running the file failed: {reason}") from None
    ns = module.__dict__
    for k, v in list(ns.items()):  # helpers defined in the file are compiled too
        if inspect.isfunction(v) and v.__code__.co_filename == str(path) and k not in SIGNATURES:
            from numba import njit

            ns[k] = njit(inline="always", error_model="numpy")(v)
    params = _params(path, ns.get("PARAMS", {}))
    n = ns.get("STATE_SIZE", 0)
    if not (isinstance(n, int) and not isinstance(n, bool) and 0 <= n <= MAX_STATE):
        raise PluginError(f"{path}: STATE_SIZE must be a whole number 0..{MAX_STATE}, got {n!r}")
    signals = _signals(path, ns.get("SIGNALS", ()))
    init = ns.get("INITIAL_STATE", (0.0,) * n)
    try:
        init = tuple(float(v) for v in init)
    except (TypeError, ValueError):
        raise PluginError(f"{path}: INITIAL_STATE must be {n} numbers") from None
    if len(init) != n or not all(map(math.isfinite, init)):
        raise PluginError(f"{path}: INITIAL_STATE has {len(init)} values; STATE_SIZE is {n}")
    fns = {}
    for name, args in SIGNATURES.items():
        fn = ns.get(name)
        needed = name == "torque" or (name == "state_rate" and n) or (name == "signals" and signals)
        if fn is None:
            if needed:
                what = {"torque": "", "state_rate": f" (STATE_SIZE is {n})",
                        "signals": " (SIGNALS are declared)"}[name]  # fmt: skip
                raise PluginError(f"{path}: no function {name}({', '.join(args)}){what}")
            fns[name] = None
            continue
        fns[name] = _function(path, name, fn, args)
    tag = f"{stem}_{digest[:16]}"
    from fjm_cli.controllers import plugin_types

    fields = [(k, int if spec.integer else float) for k, spec in params.items()]
    params_cls = plugin_types.make(f"PluginParams_{tag}", fields)
    # the loop's part: (p, plant) = the parameters (params_cls) and the nominal PlantParams
    ctl_cls = plugin_types.make(f"Plugin_{tag}", [("p", Any), ("plant", Any)])
    plugin = Plugin(
        path, digest, params, n, signals, init, fns["torque"], fns["state_rate"], fns["signals"],
        params_cls, ctl_cls,
    )  # fmt: skip
    _check_compiled(plugin)
    from fjm_cli import controllers

    controllers.register_plugin(plugin)
    return plugin


def _params(path: Path, declared: Any) -> dict[str, Param]:
    if not isinstance(declared, dict):
        raise PluginError(f"{path}: PARAMS must be a dict of name: Param(...)")
    out: dict[str, Param] = {}
    for name, spec in declared.items():
        if not (isinstance(name, str) and name.isidentifier() and not name.startswith("_")):
            raise PluginError(f"{path}: PARAMS: {name!r} is not a valid parameter name")
        if isinstance(spec, int | float) and not isinstance(spec, bool):
            spec = Param(spec)
        if not isinstance(spec, Param):
            raise PluginError(f"{path}: PARAMS[{name!r}] must be a number or Param(...)")
        d = spec.default
        if isinstance(d, bool) or not isinstance(d, int | float) or not math.isfinite(d):
            raise PluginError(f"{path}: PARAMS[{name!r}]: the default must be a finite number")
        out[name] = spec
    return out


def _signals(path: Path, declared: Any) -> tuple[tuple[str, str], ...]:
    try:
        sig = tuple((str(n), str(u)) for n, u in declared)
    except (TypeError, ValueError):
        raise PluginError(f"{path}: SIGNALS must be (name, unit) pairs") from None
    for name, _ in sig:
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
            raise PluginError(f"{path}: SIGNALS: {name!r} is not a valid signal name")
    return sig


def _function(path: Path, name: str, fn: Any, args: tuple[str, ...]) -> Any:
    from numba import njit

    if not inspect.isfunction(fn):
        raise PluginError(f"{path}: {name} must be a function (a plain def)")
    line = fn.__code__.co_firstlineno
    try:
        n_args = len(inspect.signature(fn).parameters)
    except (TypeError, ValueError):
        n_args = -1
    if n_args != len(args):
        raise PluginError(
            f"{_where(path, line)}: {name} takes {n_args} arguments; expected "
            f"{name}({', '.join(args)})"
        )
    return njit(inline="always", error_model="numpy")(fn)


def _numba_reason(err: BaseException, path: Path) -> tuple[int | None, str]:
    """The line in the plugin file and the first line of numba's message."""
    text = str(err)
    found = re.findall(r'File "([^"]+)", line (\d+)', text)
    found += re.findall(r"at (\S+) \((\d+)\)", text)
    line = next((int(n) for f, n in found if Path(f).name == path.name), None)
    text = re.sub(r"\x1b\[[0-9;]*m", "", text)
    skip = ("Failed in", "During:", "File ", "<source", "^", "No implementation", "- Of which")
    lines_ = [s.strip() for s in text.splitlines() if s.strip()]
    first = next((s for s in lines_ if not s.startswith(skip)), None)
    first = first or (lines_[0] if lines_ else type(err).__name__)
    return line, first[:200]


def _check_compiled(pl: Plugin) -> None:
    """Compile the functions for the loop's argument types and run them once on a state at
    rest: numba typing errors, allocations, outputs of the wrong length or a torque that is not
    a number are found here, with the file and line."""
    from numba import njit
    from numba.core.errors import NumbaError

    from fjm_cli.core.jit import _HAS_NRT_OPTION
    from fjm_cli.plants.single_link import PlantParams

    p = pl.params_cls(**pl.param_values({}))
    plant = PlantParams(1.35e-3, 0.216, 0.2, 0.02, 9.8, 7.47)
    n, ns = pl.state_size, len(pl.signals)
    x, r, w = np.zeros(4), (0.0,) * 5, np.array(pl.initial_state, dtype=np.float64)
    dw_buf, out_buf = np.full(n + 8, _SENTINEL), np.full(ns + 8, _SENTINEL)
    flags = {"_nrt": False} if _HAS_NRT_OPTION else {}
    torque, rate, sig = pl.torque, pl.state_rate, pl.signal_fn

    def check_t(p, plant, x, r, t, w, dw, out):  # pragma: no cover (compiled)
        return torque(p, plant, x, r, t, w)

    def check_tr(p, plant, x, r, t, w, dw, out):  # pragma: no cover
        rate(p, plant, x, r, t, w, dw[:n])
        return torque(p, plant, x, r, t, w)

    def check_ts(p, plant, x, r, t, w, dw, out):  # pragma: no cover
        sig(p, plant, x, r, t, w, out[:ns])
        return torque(p, plant, x, r, t, w)

    def check_trs(p, plant, x, r, t, w, dw, out):  # pragma: no cover
        rate(p, plant, x, r, t, w, dw[:n])
        sig(p, plant, x, r, t, w, out[:ns])
        return torque(p, plant, x, r, t, w)

    check = {(0, 0): check_t, (1, 0): check_tr, (0, 1): check_ts, (1, 1): check_trs}[
        (int(n > 0), int(ns > 0))
    ]
    checker = njit(error_model="numpy", **flags)(check)
    try:
        tau = checker(p, plant, x, r, 0.0, w, dw_buf, out_buf)
    except NumbaError as err:
        line, first = _numba_reason(err, pl.path)
        if "Only accept returning of array passed" in str(err) or "NRT" in str(err):
            first = "it allocates memory (np.zeros, lists, ...), which the loop cannot"
        raise PluginError(f"{_where(pl.path, line)}: numba cannot compile it: {first}") from None
    except Exception as err:
        line = _line_of(err, pl.path)
        raise PluginError(
            f"{_where(pl.path, line)}: failed on a state at rest: {type(err).__name__}: {err}"
        ) from None
    if not isinstance(tau, float | int) or isinstance(tau, bool):
        raise PluginError(f"{pl.path}: torque must return a number, got {type(tau).__name__}")
    for what, buf, size in (("state_rate", dw_buf, n), ("signals", out_buf, ns)):
        if np.any(buf[size:] != _SENTINEL):
            raise PluginError(
                f"{pl.path}: {what} writes beyond its {size} values "
                f"({'STATE_SIZE' if what == 'state_rate' else 'SIGNALS'} is {size})"
            )
        missing = np.flatnonzero(buf[:size] == _SENTINEL)
        if missing.size:
            raise PluginError(
                f"{pl.path}: {what} leaves {missing.size} of its {size} values unwritten "
                f"(index {int(missing[0])} first); write every one"
            )


# ------------------------------------------------------------------------------ template
TEMPLATE = '''"""{name}: a controller for fjm (a template written by `fjm init controller`).

It runs as written: a motor PD around the link reference, with an integral of the link error
as its one state. Replace the law with yours; keep the names and the arguments.

Use it from an experiment file (the path is relative to that file):

    controller:
      kind: plugin
      module: {file}
      params: {{kp: 40.0}}
"""

import numpy as np

from fjm_cli import Param

# name: Param(default, unit, low, high, doc); a whole-number default makes a whole-number one
PARAMS = {{
    "kp": Param(20.0, unit="N m/rad", low=0.0, doc="motor position gain"),
    "kd": Param(2.0, unit="N m s/rad", low=0.0, doc="motor velocity gain"),
    "ki": Param(1.0, unit="N m/(rad s)", low=0.0, doc="gain of the integral of the link error"),
}}
STATE_SIZE = 1  # w[0]: the integral of the link error q_ld - q_l [rad s]
INITIAL_STATE = (0.0,)
SIGNALS = (("link_error_integral", "rad s"),)  # recorded in the trace


def torque(p, plant, x, r, t, w):
    """The commanded motor torque [N m]. x = [q_l, dq_l, q_r, dq_r] as measured;
    r = (q_ld, dq_ld, ddq_ld, d3, d4); plant = the experiment's plant section."""
    gravity = plant.mass * plant.gravity * plant.com_distance * np.sin(r[0])
    theta_d = r[0] + gravity / plant.stiffness  # the motor angle that holds q_ld at rest
    return gravity + p.kp * (theta_d - x[2]) - p.kd * x[3] + p.ki * w[0]


def state_rate(p, plant, x, r, t, w, dw):
    """dw/dt into dw (STATE_SIZE values); nothing may allocate here."""
    dw[0] = r[0] - x[0]


def signals(p, plant, x, r, t, w, out):
    """The SIGNALS, in order, into out."""
    out[0] = w[0]
'''


def template(name: str) -> str:
    """The text of a plugin file named ``name``.py that runs as written."""
    return TEMPLATE.format(name=name, file=f"{name}.py")
