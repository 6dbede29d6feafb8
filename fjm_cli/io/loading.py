"""Reading experiment files: the shipped names, overlays, ``--set`` and the name a run gets."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml

from fjm_cli.io import kinds
from fjm_cli.io.experiment import Experiment, validate
from fjm_cli.io.overrides import _UNIONS, apply_overrides
from fjm_cli.io.yamlio import (
    MAX_FILE_BYTES,
    ExperimentError,
    load_yaml,
)


def read_text_file(path: str | Path, what: str = "experiment") -> str:
    """The text of a small input file, or an ExperimentError that says what is wrong with it.
    OS failures other than a missing file (permission, I/O) propagate as OSError (exit 4)."""
    p = resolve_input(path)
    if p.is_dir():
        raise ExperimentError(f"{p}: is a folder, not {what} file")
    if not p.exists():
        hint = f"; shipped ones: {', '.join(shipped()[:6])}, ..." if shipped() else ""
        raise ExperimentError(f"{p}: no such {what} file{hint}")
    import stat

    if not stat.S_ISREG(p.stat().st_mode):  # a FIFO would hang, /dev/zero never ends
        raise ExperimentError(f"{p}: not a regular file; expected a YAML {what} file")
    with open(p, "rb") as fh:  # the size a file reports is not trusted: read at most limit + 1
        raw = fh.read(MAX_FILE_BYTES + 1)
    if len(raw) > MAX_FILE_BYTES:
        raise ExperimentError(
            f"{p}: more than {MAX_FILE_BYTES} bytes; {what} files are at most that"
        )
    try:
        if b"\0" in raw:
            raise UnicodeDecodeError("utf-8", raw, raw.index(b"\0"), raw.index(b"\0") + 1, "NUL")
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ExperimentError(f"{p}: not a text file (binary?); expected YAML") from None


SHIPPED = Path(__file__).resolve().parent.parent / "configs"


def shipped() -> list[str]:
    """The experiments and overlays installed with fjm, as ``fjm run`` takes them."""
    if not SHIPPED.is_dir():
        return []
    return sorted(str(f.relative_to(SHIPPED).with_suffix("")) for f in SHIPPED.glob("*/*.yaml"))


def resolve_input(path: str | Path) -> Path:
    """``path`` if it exists, else a shipped file of that name (``paper/cnn`` is
    configs/paper/cnn.yaml of the installed package), else ``path``."""
    p = Path(path)
    if p.exists() or p.is_absolute():
        return p
    in_configs = p.parts[:1] == ("configs",) and len(p.parts) > 1
    for name in [p, Path(*p.parts[1:])] if in_configs else [p]:
        for cand in (SHIPPED / name, SHIPPED / name.with_name(name.name + ".yaml")):
            if cand.is_file():
                return cand
    return p


def parse_yaml_file(path: str | Path, what: str = "experiment") -> Any:
    """Parse a YAML input file; malformed or oversized YAML is an ExperimentError."""
    p = Path(path)
    text = read_text_file(p, what)
    try:
        return load_yaml(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        reason = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise ExperimentError(f"{p}: malformed YAML{where}: {str(reason)[:200]}") from None
    except RecursionError:  # belt and braces: _check_size limits the depth first
        raise ExperimentError(f"{p}: YAML nested too deeply") from None


def _beside(section: Any, kind: str, key: str, named_in: Path) -> Any:
    """``section`` with its relative path ``key`` made relative to the file that names it,
    when the section is of ``kind``: a trajectory's CSV file, a plugin's module."""
    if not (
        isinstance(section, dict) and section.get("kind") == kind
        and isinstance(section.get(key), str)
    ):  # fmt: skip
        return section
    path = Path(section[key]).expanduser()
    if path.is_absolute():
        return section
    return {**section, key: os.path.normpath(resolve_input(named_in).resolve().parent / path)}


def read_raw(path: str | Path, what: str = "experiment") -> dict[str, Any]:
    """Parse an experiment (or overlay) file to a plain dict (no validation)."""
    p = Path(path)
    data = parse_yaml_file(p, what)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ExperimentError(f"{p}: the {what} must be a mapping, got {type(data).__name__}")
    r = data.get("reference")
    if isinstance(r, list):  # a chain's, one per joint
        data = {**data, "reference": [_beside(x, "trajectory", "file", p) for x in r]}
    elif isinstance(r, dict):
        data = {**data, "reference": _beside(r, "trajectory", "file", p)}
    if isinstance(data.get("controller"), dict):
        data = {**data, "controller": _beside(data["controller"], "plugin", "module", p)}
    return data


def deep_merge(base: dict[str, Any], overlay: dict[str, Any]) -> dict[str, Any]:
    """``overlay`` on top of ``base``: mappings merge key by key, anything else replaces."""
    out = dict(base)
    for k, v in overlay.items():
        out[k] = (
            deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
        )
    return out


def read_with_overlays(path: str | Path, overlays: list[str | Path] | None = None) -> dict:
    """The experiment file with each ``--overlay`` file merged on top, in order."""
    data = read_raw(path)
    for ov in overlays or []:
        layer = read_raw(ov, "overlay")
        data = _drop_switched_kinds(deep_merge(data, layer), layer)
    return data


def _drop_switched_kinds(merged: dict[str, Any], layer: dict[str, Any]) -> dict[str, Any]:
    """Where a layer sets the ``kind`` of a union section, keep only the fields of the new kind
    (as ``--set`` does): the old kind's fields would otherwise be unknown fields."""
    for dotted, variants in _UNIONS.items():
        keys = dotted.split(".")
        node_l: Any = layer
        node_m: Any = merged
        for k in keys:
            node_l = node_l.get(k) if isinstance(node_l, dict) else None
            node_m = node_m.get(k) if isinstance(node_m, dict) else None
        kind = node_l.get("kind") if isinstance(node_l, dict) else None
        if isinstance(node_m, dict) and isinstance(kind, str):
            model = variants.get(kind)
            if model is not None:
                for k in [k for k in node_m if k not in model.model_fields]:
                    del node_m[k]
    return merged


def load_experiment(
    path: str | Path,
    overrides: list[str] | None = None,
    overlays: list[str | Path] | None = None,
) -> Experiment:
    """Read, merge ``--overlay`` files, apply ``--set`` overrides, validate."""
    data = read_with_overlays(path, overlays)
    data = apply_overrides(data, overrides or [], source=str(path))
    source = " + ".join([str(path), *map(str, overlays or [])])
    exp = validate(data, source)
    if overlays or overrides:
        original = read_raw(path)
        if exp.reported:
            exp = only_if_reported(exp, original)
        exp = named_for_what_it_is(exp, original, overrides or [])
    return exp


def named_for_what_it_is(
    exp: Experiment, original: dict[str, Any], overrides: list[str]
) -> Experiment:
    """A run whose controller --set or an overlay switched is named after it: the file's name
    plus the new controller (paper-cnn with the RBF network is paper-cnn+rbf), unless the name
    itself was set."""
    if any(o.split("=", 1)[0].strip() == "name" for o in overrides):
        return exp
    try:
        before = kinds.label(validate(original).to_dict())
    except ExperimentError:
        return exp
    after = kinds.label(exp.to_dict())
    if before == after:
        return exp
    return exp.model_copy(update={"name": f"{exp.name}+{after}"[:80]})


def only_if_reported(exp: Experiment, original: dict[str, Any]) -> Experiment:
    """``exp`` without its ``reported`` values unless it is still the experiment they were
    published for (the file as written, up to name and description)."""

    def core(d: dict[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in d.items() if k not in {"name", "description", "reported"}}

    try:
        same = core(validate(original).to_dict()) == core(exp.to_dict())
    except ExperimentError:
        same = False
    return exp if same else exp.model_copy(update={"reported": {}})
