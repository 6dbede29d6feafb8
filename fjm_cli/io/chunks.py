"""HDF5 chunks encoded off the main thread: what lets a trace's compression run beside the loop.

h5py compresses a chunk inside HDF5 while it holds the interpreter lock, so a trace's gzip (some
0.15 s of CPU for the paper's 30 s run, longer than the loop itself) ran after the loop, one core
busy. Here a chunk goes through the same filter pipeline as HDF5's, in the same order (shuffle,
deflate, Fletcher-32; ``PIPELINE``) in a pool of threads: ``zlib`` works without the
interpreter lock, and so does the compiled loop (``nogil``, ``fjm_cli.core.jit.jit_loop``),
so the chunks of a trace are compressed on the second core while the loop computes the next
rows. The trace writer stores them as they are (``write_direct_chunk``), and HDF5 checks their
checksums on every read (``tests/test_trace.py`` reads them back bit for bit).
"""

from __future__ import annotations

import os
import zlib
from concurrent.futures import ThreadPoolExecutor

import h5py
import numpy as np

PIPELINE = (h5py.h5z.FILTER_SHUFFLE, h5py.h5z.FILTER_DEFLATE, h5py.h5z.FILTER_FLETCHER32)
THREADS = 2


def pipeline(ds: h5py.Dataset) -> tuple[int, ...]:
    """The filter ids of ``ds``'s pipeline, in the order HDF5 applies them on writing."""
    plist = ds.id.get_create_plist()
    return tuple(plist.get_filter(i)[0] for i in range(plist.get_nfilters()))


def fletcher32(data: bytes) -> int:
    """HDF5's Fletcher-32 (``H5_checksum_fletcher32``) of ``data``: over 16-bit big-endian words
    (an odd last byte is the high byte of a last word), sum1 = sum w_i and sum2 = sum of the
    running sum1, each folded to 1..65535 by end-around carry (0 only when it is 0), as the
    C loop's carries give; (sum2 << 16) | sum1."""
    if len(data) % 2:
        data += b"\0"
    w = np.frombuffer(data, dtype=">u2").astype(np.int64)
    n = w.size
    if n > 1 << 24:  # sum2 < 65535 n^2 / 2 must stay within int64
        raise ValueError(f"a chunk of {len(data)} bytes is too large for fletcher32 here")
    s1 = int(w.sum())
    s2 = int(np.dot(w, np.arange(n, 0, -1, dtype=np.int64)))

    def fold(s: int) -> int:
        return 0 if s == 0 else (s - 1) % 65535 + 1

    return (fold(s2) << 16) | fold(s1)


def encode_chunk(chunk: np.ndarray, level: int) -> bytes:
    """The bytes HDF5 stores for ``chunk`` (a whole chunk in the file's byte order) through
    ``PIPELINE``: bytes shuffled by element size, zlib at ``level`` (HDF5's ``compress2``),
    the Fletcher-32 of that appended little-endian."""
    a = np.ascontiguousarray(chunk)
    raw = a.view(np.uint8).reshape(-1, a.itemsize).T.tobytes()
    packed = zlib.compress(raw, level)
    return packed + fletcher32(packed).to_bytes(4, "little")


_POOL: ThreadPoolExecutor | None = None


def pool() -> ThreadPoolExecutor:
    """The encoding threads, started at the first trace of the process."""
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max_workers=THREADS, thread_name_prefix="fjm-chunks")
    return _POOL


def _forget_pool() -> None:  # a forked child has the pool object but none of its threads
    global _POOL
    _POOL = None


os.register_at_fork(after_in_child=_forget_pool)
