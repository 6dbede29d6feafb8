"""Atomic file output: write to a temporary file or folder beside the target, then rename.

Every folder fjm writes carries a small manifest (``.fjm.json``); ``--force`` replaces only
folders that have one. Temporary names carry the writer's pid (``.NAME.fjm-PID-XXXX.tmp``), so
that the leftovers of a killed process are recognised and removed by the next writer. Files
and folders get the permissions the umask allows, as ``open`` and ``mkdir`` would give them.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

MANIFEST = ".fjm.json"
_STALE = re.compile(r"^\.(?P<name>.+)\.fjm-(?:old-)?(?P<pid>\d+)-.*\.tmp$")


class OutputDirError(ValueError):
    """The output folder cannot be used (exists and is not empty, without --force)."""


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale(folder: Path, name: str) -> list[Path]:
    """Remove temporary files and folders for ``name`` in ``folder`` left by dead processes."""
    removed: list[Path] = []
    if not folder.is_dir():
        return removed
    try:
        entries = list(folder.iterdir())
    except OSError:
        return removed
    for entry in entries:
        m = _STALE.match(entry.name)
        if not m or m["name"] != name or _alive(int(m["pid"])):
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                entry.unlink()
        removed.append(entry)
    return removed


def _prefix(name: str, old: bool = False) -> str:
    return f".{name}.fjm-{'old-' if old else ''}{os.getpid()}-"


@contextlib.contextmanager
def atomic_path(target: str | Path) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; on success rename it onto the target."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    clean_stale(target.parent, target.name)
    fd, tmp = tempfile.mkstemp(prefix=_prefix(target.name), suffix=".tmp", dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o666 & ~_umask())
    try:
        yield tmp_path
        os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_text(target: str | Path, text: str) -> None:
    with atomic_path(target) as tmp, open(tmp, "w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())


def is_fjm_folder(path: Path) -> bool:
    return (path / MANIFEST).is_file()


def write_manifest(folder: Path, kind: str) -> None:
    from fjm_cli import __version__

    write_text(folder / MANIFEST, json.dumps({"written_by": "fjm", "kind": kind,
                                              "fjm_version": __version__}) + "\n")  # fmt: skip


def check_target(path: Path) -> None:
    """Refuse output folders that no command should ever replace: /, the current folder and
    its ancestors."""
    resolved = path.resolve()
    cwd = Path.cwd().resolve()
    if resolved == Path(resolved.anchor) or resolved == cwd or resolved in cwd.parents:
        raise OutputDirError(
            f"{path}: refusing to write into the current folder, one of its parents or the "
            "root; give --out a new folder"
        )


def check_output_dir(path: Path, force: bool) -> None:
    check_target(path)
    if path.exists() and not path.is_dir():
        raise OutputDirError(f"{path}: exists and is not a folder")
    if path.is_dir() and any(path.iterdir()):
        if not force:
            raise OutputDirError(f"{path}: output folder is not empty (use --force to replace it)")
        if not is_fjm_folder(path):
            raise OutputDirError(
                f"{path}: not a folder fjm wrote (no {MANIFEST}); --force replaces only fjm's "
                "own output folders. Choose another --out, or empty the folder yourself"
            )


@contextlib.contextmanager
def staged_dir(target: str | Path, force: bool = False, kind: str = "run") -> Iterator[Path]:
    """A temporary folder that replaces ``target`` as a whole when the block succeeds.

    On any error the temporary folder is removed and ``target`` is left as it was. The new
    folder carries the manifest that marks it as fjm's.
    """
    target = Path(target)
    check_output_dir(target, force)
    target.parent.mkdir(parents=True, exist_ok=True)
    clean_stale(target.parent, target.name)
    tmp = Path(tempfile.mkdtemp(prefix=_prefix(target.name), suffix=".tmp", dir=target.parent))
    os.chmod(tmp, 0o777 & ~_umask())
    try:
        yield tmp
        write_manifest(tmp, kind)
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=_prefix(target.name, True), suffix=".tmp",
                                        dir=target.parent))  # fmt: skip
            os.rmdir(old)
            os.replace(target, old)
            os.replace(tmp, target)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, target)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def is_disk_full(err: BaseException) -> bool:
    """True for ENOSPC/EDQUOT, also when HDF5 reports it inside another exception's text."""
    if isinstance(err, OSError) and err.errno in (errno.ENOSPC, errno.EDQUOT):
        return True
    text = str(err)
    return "errno = 28" in text or "No space left on device" in text


def free_bytes(folder: Path) -> int:
    """Free space where ``folder`` is (or would be) created."""
    p = folder
    while not p.exists() and p != p.parent:
        p = p.parent
    return shutil.disk_usage(p).free
