"""HDF5 traces: writer and reader of ``SimResult``.

Layout (plain h5py can read it):
    /time                 float64 (n,)   dimension scale, attrs: units
    /signals/<name>       float64 (n,)   attrs: units; dimension 0 attached to /time
    /metrics              group          attrs: one per metrics.json key (null -> NaN)
    / (root attrs)        name, status, t_end, diverged_at, experiment_yaml, metrics_json,
                          fjm_version, git_describe, created, format = "fjm-trace/1"
Datasets are chunked and gzip-compressed.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from fjm_cli.atomic import atomic_path
from fjm_cli.config import dump_yaml, load_yaml
from fjm_cli.provenance import stamp
from fjm_cli.result import SimResult

FORMAT = "fjm-trace/1"


def _dataset(group: h5py.Group, name: str, data: np.ndarray, units: str) -> h5py.Dataset:
    n = max(1, data.shape[0])
    ds = group.create_dataset(
        name,
        data=data,
        chunks=(min(n, 8192),),
        compression="gzip",
        compression_opts=4,
        shuffle=True,
    )
    ds.attrs["units"] = units
    return ds


def write_trace(path: str | Path, result: SimResult) -> None:
    """Write ``result`` to ``path`` atomically."""
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["format"] = FORMAT
        for k, v in stamp().items():
            f.attrs[k] = v
        f.attrs["name"] = result.name
        f.attrs["status"] = result.status
        f.attrs["t_end"] = result.t_end
        f.attrs["diverged_at"] = math.nan if result.diverged_at is None else result.diverged_at
        f.attrs["experiment_yaml"] = dump_yaml(result.experiment)
        f.attrs["metrics_json"] = json.dumps(result.metrics)
        time = _dataset(f, "time", result.time, result.units["time"])
        time.make_scale("time")
        sig = f.create_group("signals")
        for name, data in result.signals.items():
            if name == "time":
                continue
            ds = _dataset(sig, name, data, result.units.get(name, ""))
            ds.dims[0].attach_scale(time)
        m = f.create_group("metrics")
        for k, v in result.metrics.items():
            if isinstance(v, str):
                m.attrs[k] = v
            else:
                m.attrs[k] = math.nan if v is None else float(v)


def _str(x: Any) -> str:
    return x.decode() if isinstance(x, bytes) else str(x)


def read_trace(path: str | Path) -> SimResult:
    """Read a trace written by ``write_trace``."""
    path = Path(path)
    with h5py.File(path, "r") as f:
        if _str(f.attrs.get("format", "")) != FORMAT:
            raise ValueError(f"{path}: not an fjm trace (format {f.attrs.get('format')!r})")
        signals = {"time": f["time"][()]}
        units = {"time": _str(f["time"].attrs["units"])}
        for name, ds in f["signals"].items():
            signals[name] = ds[()]
            units[name] = _str(ds.attrs["units"])
        metrics = json.loads(_str(f.attrs["metrics_json"]))
        diverged_at = float(f.attrs["diverged_at"])
        return SimResult(
            name=_str(f.attrs["name"]),
            signals=signals,
            units=units,
            status=_str(f.attrs["status"]),
            t_end=float(f.attrs["t_end"]),
            diverged_at=None if math.isnan(diverged_at) else diverged_at,
            metrics=metrics,
            experiment=load_yaml(_str(f.attrs["experiment_yaml"])),
        )


def provenance(path: str | Path) -> dict[str, str]:
    with h5py.File(path, "r") as f:
        return {k: _str(f.attrs[k]) for k in ("fjm_version", "git_describe", "created")}
