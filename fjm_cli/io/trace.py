"""HDF5 traces: writer and reader of ``SimResult``.

Layout fjm-trace/3 (netCDF-4 / CF readable: ``xarray.open_dataset(path, engine="h5netcdf")``
gives every signal against time and joint; plain h5py reads it too):
    /time                 float64 (n,)      dimension scale; units, long_name, standard_name, axis
    /joint                int64 (joints,)   dimension scale: the joint (plant.links item) 0..n-1
    /<signal>             float64 (n, joints)  units, long_name; dimensions time and joint
    /metrics              group          attrs: one per scalar metrics.json key (null -> NaN)
    / (root attrs)        Conventions = "CF-1.8", title, name, status, t_end, diverged_at,
                          experiment_yaml, metrics_json, fjm_version, git_describe, created,
                          plant_kind, joints, format = "fjm-trace/3"
A single link is the chain of one joint: its signals are (n, 1), and ``read_trace`` gives them
back as 1-D arrays, as ``simulate`` does. Datasets are chunked, gzip-compressed and
fletcher32-checksummed; the file uses the HDF5 1.10 format, whose metadata is checksummed too.
The writer encodes the chunks through those filters itself, in threads beside the loop
(``fjm_cli.io.chunks``), and HDF5 stores them as they are: any HDF5 reader decodes them.
The reader also reads fjm-trace/2 (1-D signals at the root) and fjm-trace/1 (1-D signals under
/signals/), written by earlier versions.
"""

from __future__ import annotations

import collections
import contextlib
import errno
import json
import math
import os
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from fjm_cli.io import chunks
from fjm_cli.io.atomic import atomic_path, free_bytes, is_disk_full, json_text
from fjm_cli.io.provenance import stamp
from fjm_cli.io.result import LONG_NAMES, SimResult
from fjm_cli.io.yamlio import dump_yaml, load_yaml

FORMAT = "fjm-trace/3"
FORMATS = ("fjm-trace/1", "fjm-trace/2", FORMAT)


class TraceError(ValueError):
    """A file that is not a readable fjm trace (truncated, corrupt, foreign or incomplete)."""


REQUIRED = ("q_l", "dq_l", "q_r", "dq_r", "q_ld", "e1", "tau")  # what every figure needs
CHUNK_ROWS = 8192
MAX_PENDING = 2  # chunk rows encoding at once (each CHUNK_ROWS x columns doubles)


def estimate_bytes(n_rows: int, n_signals: int) -> int:
    """Upper bound of a trace's size on disk: uncompressed samples plus HDF5 overhead."""
    return 8 * n_rows * (n_signals + 1) + (1 << 20)


class _GuardedFile:
    """The file object under h5py (its ``fileobj`` driver). The first failed write (disk full)
    is kept in ``error``, and later writes are discarded while positions stay consistent, so
    that HDF5 can still close the file: a failed HDF5 close crashes h5py at garbage collection
    (seen with h5py 3.16, a segmentation fault). A Ctrl-C or SIGTERM that lands inside a call
    from HDF5 is held in ``pending`` (HDF5 must not see it) and raised by the writer after."""

    def __init__(self, path: Path) -> None:
        self.fh = open(path, "w+b")  # noqa: SIM115 (closed by TraceWriter)
        self.error: OSError | None = None
        self.pending: BaseException | None = None
        self.pos = 0

    def _guard(self, op, *args):
        while True:
            try:
                return op(*args)
            except OSError as err:
                self.error = err
                return None
            except KeyboardInterrupt as err:  # the handler has run; finish the operation
                self.pending = err

    def _write_at(self, data: bytes) -> int:
        self.fh.seek(self.pos)
        return self.fh.write(data)

    def _read_at(self, n: int) -> bytes:
        self.fh.seek(self.pos)
        return self.fh.read(n)

    def write(self, data: bytes) -> int:
        if self.error is None and self._guard(self._write_at, data) is not None:
            self.pos = self.fh.tell()
            return len(data)
        self.pos += len(data)
        return len(data)

    def read(self, n: int = -1) -> bytes:
        data = self._guard(self._read_at, n) or b""
        self.pos += len(data)
        return data

    def seek(self, offset: int, whence: int = 0) -> int:
        end = max(self.pos, os.fstat(self.fh.fileno()).st_size)
        self.pos = {0: offset, 1: self.pos + offset, 2: end + offset}[whence]
        return self.pos

    def tell(self) -> int:
        return self.pos

    def truncate(self, size: int | None = None) -> int:
        if self.error is None:
            self._guard(self.fh.truncate, size)
        return self.pos if size is None else size

    def flush(self) -> None:
        if self.error is None:
            self._guard(self.fh.flush)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.fh.close()


class TraceWriter:
    """Streams recorded rows into ``path`` (atomically: a temporary file renamed at the end).

    ``append(rows)`` takes a (n, 1 + n_signals) block in column order (time first), so memory
    stays bounded whatever the run's length. ``close(result)`` writes the attributes and
    renames; ``abort()`` removes the temporary file. A disk that fills up raises OSError(ENOSPC).
    """

    def __init__(self, path: str | Path, columns: tuple[tuple[str, str], ...] = ()) -> None:
        self.path = Path(path)
        self._ctx = atomic_path(self.path)
        self.tmp = self._ctx.__enter__()
        self.n = 0  # rows handed to the datasets (the block holds ``_fill`` more)
        self.datasets: list[h5py.Dataset] = []
        self.direct, self._fill, self._queue = False, 0, collections.deque()
        self.file = _GuardedFile(self.tmp)
        try:
            # the 1.10 format checksums its metadata and fletcher32 each chunk, so that a
            # damaged file is an error on reading, not garbage or a hang of an older HDF5
            self.f = h5py.File(self.file, "w", libver=("v110", "latest"))
        except BaseException as err:
            self.abort()
            raise _as_os_error(err, self.path) from None
        if columns:
            self.start(columns)

    def start(self, columns: tuple[tuple[str, str], ...], joints: int | None = None) -> None:
        """Create the datasets: (name, unit) per column, time first; ``joints`` columns per
        signal for a chain (None: the single link, one)."""
        self.columns = columns
        self.plant_kind = "single-link" if joints is None else "chain"
        self.joints = joints or 1
        w = self.joints
        try:
            opts = dict(
                dtype="f8", compression="gzip", compression_opts=4, shuffle=True, fletcher32=True
            )
            self.datasets = []
            time = self.f.create_dataset(
                "time", shape=(0,), maxshape=(None,), chunks=(CHUNK_ROWS,), **opts
            )
            time.attrs.update(units=columns[0][1], long_name="time", standard_name="time", axis="T")
            time.make_scale("time")
            joint = self.f.create_dataset("joint", data=np.arange(w, dtype=np.int64))
            joint.attrs.update(units="1", long_name="joint (item of plant.links)")
            joint.make_scale("joint")
            self.datasets.append(time)
            for name, units in columns[1:]:
                ds = self.f.create_dataset(
                    name, shape=(0, w), maxshape=(None, w), chunks=(CHUNK_ROWS, w), **opts
                )
                ds.attrs["units"] = units
                ds.attrs["long_name"] = LONG_NAMES.get(name, name.replace("_", " "))
                ds.dims[0].attach_scale(time)
                ds.dims[1].attach_scale(joint)
                self.datasets.append(ds)
            # the chunks are encoded by fjm_cli.io.chunks when HDF5 would apply the same
            # pipeline; otherwise (another h5py's order) h5py writes them
            self.direct = all(chunks.pipeline(ds) == chunks.PIPELINE for ds in self.datasets)
            self._block = np.zeros((CHUNK_ROWS, 1 + (len(columns) - 1) * w))
            self._fill = 0
            self._queue: collections.deque = collections.deque()
        except BaseException as err:
            self.abort()
            raise _as_os_error(err, self.path) from None

    def append(self, rows: np.ndarray) -> None:
        """A block of record-buffer rows: time, then ``joints`` columns per signal (copied:
        the caller may reuse ``rows``)."""
        try:
            i, m = 0, rows.shape[0]
            while i < m:
                take = min(CHUNK_ROWS - self._fill, m - i)
                self._block[self._fill : self._fill + take] = rows[i : i + take]
                self._fill += take
                i += take
                if self._fill == CHUNK_ROWS:
                    self._submit()
            self._store(wait=False)
        except BaseException as err:
            self.abort()
            raise _as_os_error(err, self.path) from None

    def _submit(self) -> None:
        """Hand the filled rows of the block to the encoding threads as one chunk per dataset."""
        block, rows, k = self._block, self._fill, self.n // CHUNK_ROWS
        self._block, self._fill = np.zeros_like(block), 0
        self.n += rows
        if not self.direct:
            self._queue.append((k, rows, block))
            return
        level = self.datasets[0].compression_opts
        parts = [chunks.pool().submit(chunks.encode_chunk, col, level)
                 for col in self._columns_of(block)]  # fmt: skip
        self._queue.append((k, rows, parts))
        while len(self._queue) > MAX_PENDING:  # bounded memory: wait for the oldest
            self._store(wait=True, one=True)

    def _columns_of(self, block: np.ndarray) -> list[np.ndarray]:
        """One whole chunk per dataset from a block of rows, in the datasets' byte order."""
        w = self.joints
        out = [np.ascontiguousarray(block[:, 0], dtype=self.datasets[0].dtype)]
        for s, ds in enumerate(self.datasets[1:]):
            out.append(np.ascontiguousarray(block[:, 1 + s * w : 1 + (s + 1) * w], dtype=ds.dtype))
        return out

    def _store(self, wait: bool, one: bool = False) -> None:
        """Write the encoded chunks, in order: those done (all of them with ``wait``)."""
        while self._queue:
            k, rows, parts = self._queue[0]
            if self.direct and not wait and not all(p.done() for p in parts):
                return
            self._queue.popleft()
            start, end = k * CHUNK_ROWS, k * CHUNK_ROWS + rows
            cols = None if self.direct else self._columns_of(parts)
            for j, ds in enumerate(self.datasets):
                ds.resize(end, axis=0)  # only ever grows: a shrink would re-encode a chunk
                if cols is None:
                    ds.id.write_direct_chunk((start,) + (0,) * (ds.ndim - 1), parts[j].result())
                else:
                    ds[start:end] = cols[j][:rows]
            self._check()
            if one:
                return

    def close(self, result: SimResult) -> None:
        try:
            if self._fill:
                self._submit()  # the last chunk, zero beyond the rows (HDF5's fill value)
            self._store(wait=True)
            f = self.f
            f.attrs["format"] = FORMAT
            f.attrs["Conventions"] = "CF-1.8"
            f.attrs["title"] = f"fjm closed-loop run {result.name}: {result.status}"
            for k, v in stamp().items():
                f.attrs[k] = v
            f.attrs["name"] = result.name
            f.attrs["status"] = result.status
            f.attrs["t_end"] = result.t_end
            f.attrs["diverged_at"] = math.nan if result.diverged_at is None else result.diverged_at
            f.attrs["plant_kind"] = self.plant_kind
            f.attrs["joints"] = self.joints
            f.attrs["experiment_yaml"] = dump_yaml(result.experiment)
            f.attrs["metrics_json"] = json_text(result.metrics)
            m = f.create_group("metrics")
            for k, v in result.metrics.items():
                if isinstance(v, str):
                    m.attrs[k] = v
                elif isinstance(v, int | float) or v is None:
                    m.attrs[k] = math.nan if v is None else float(v)
            f.close()
            self.f = None
            self._check()
            os.fsync(self.file.fh.fileno())
            self.file.close()
            self._ctx.__exit__(None, None, None)
        except BaseException as err:
            self.abort()
            raise _as_os_error(err, self.path) from None

    def _check(self) -> None:
        if self.file.pending is not None:
            raise self.file.pending
        if self.file.error is not None:
            raise self.file.error

    def abort(self) -> None:
        for item in getattr(self, "_queue", ()):
            for part in item[2] if getattr(self, "direct", False) else ():
                part.cancel()  # those running only encode in memory: not waited for
        self._queue = collections.deque()
        f = getattr(self, "f", None)
        self.f = None
        self.datasets = []
        if f is not None:
            with contextlib.suppress(Exception):
                f.close()
        if getattr(self, "file", None) is not None:
            self.file.close()
        with contextlib.suppress(Exception):
            self._ctx.__exit__(RuntimeError, RuntimeError("aborted"), None)


def _as_os_error(err: BaseException, path: Path) -> BaseException:
    if is_disk_full(err):
        return OSError(errno.ENOSPC, "no space left on device while writing the trace", str(path))
    return err


def write_trace(path: str | Path, result: SimResult) -> None:
    """Write ``result`` to ``path`` atomically (the in-memory counterpart of TraceWriter)."""
    names = ["time", *(n for n in result.signals if n != "time")]
    columns = tuple((n, result.units.get(n, "")) for n in names)
    joints = next((v.shape[1] for v in result.signals.values() if v.ndim == 2), None)
    rows = len(result.time)
    need = estimate_bytes(rows, 1 + (len(names) - 1) * (joints or 1))
    check_space(Path(path).parent, need)
    w = TraceWriter(path)
    w.start(columns, joints)
    w.append(np.column_stack([result.signals[n].reshape(rows, -1) for n in names]))
    w.close(result)


def check_space(folder: Path, need: int) -> None:
    """OSError(ENOSPC) before writing when ``need`` bytes would not fit in ``folder``."""
    free = free_bytes(folder)
    if need > free:
        raise OSError(
            errno.ENOSPC,
            f"the trace needs up to {need / 2**20:.1f} MiB but {folder} has "
            f"{free / 2**20:.1f} MiB free; record fewer rows with a larger "
            "simulation.record_every",
            str(folder),
        )


def _str(x: Any) -> str:
    return x.decode() if isinstance(x, bytes) else str(x)


def read_trace(path: str | Path) -> SimResult:
    """Read a trace written by ``write_trace``."""
    path = Path(path)
    try:
        return _read(path)
    except TraceError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as err:
        reason = str(err).splitlines()[0][:120] if str(err) else type(err).__name__
        if isinstance(err, PermissionError):
            raise
        raise TraceError(f"{path}: not a readable fjm trace ({reason})") from None


def _read(path: Path) -> SimResult:
    if not h5py.is_hdf5(path):
        raise TraceError(f"{path}: not an HDF5 file (truncated, corrupt or another format)")
    with h5py.File(path, "r") as f:
        fmt = _str(f.attrs.get("format", ""))
        if fmt not in FORMATS:
            raise TraceError(f"{path}: not an fjm trace (format {f.attrs.get('format')!r})")
        group = f["signals"] if fmt == "fjm-trace/1" and "signals" in f else f
        missing = [n for n in REQUIRED if n not in group]
        if "time" not in f or missing:
            raise TraceError(f"{path}: incomplete trace, missing {', '.join(missing or ['time'])}")
        signals = {"time": f["time"][()]}
        units = {"time": _str(f["time"].attrs["units"])}
        n = len(signals["time"])
        per_joint = fmt == FORMAT
        joints = int(f.attrs.get("joints", 1)) if per_joint else None
        squeeze = not per_joint or _str(f.attrs.get("plant_kind", "")) == "single-link"
        shape = (n, joints) if per_joint else (n,)
        for name, ds in group.items():
            if name in ("time", "joint") or not isinstance(ds, h5py.Dataset):
                continue
            signals[name] = ds[()]
            if signals[name].shape != shape:
                raise TraceError(
                    f"{path}: signal {name} has shape {signals[name].shape}, not {shape}"
                )
            if per_joint and squeeze:
                signals[name] = signals[name][:, 0]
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
