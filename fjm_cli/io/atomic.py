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
from typing import Any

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


def clean_start(folder: Path, names: tuple[str, ...]) -> None:
    """Remove what a study killed while it made ``folder`` left of the files it writes first
    (``names``): their temporaries, fjm's own by their dead writer's pid. The same command
    then starts the study again; a live writer's temporaries and every other file stay."""
    for name in names:
        clean_stale(folder, name)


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


def json_safe(doc: Any) -> tuple[Any, list[str]]:
    """``doc`` with every non-finite float replaced by None, and the paths replaced: JSON has
    no Infinity or NaN."""
    import math

    bad: list[str] = []

    def walk(x: Any, path: str) -> Any:
        if isinstance(x, float) and not math.isfinite(x):
            bad.append(f"{path} ({x})")
            return None
        if isinstance(x, dict):
            return {k: walk(v, f"{path}.{k}" if path else str(k)) for k, v in x.items()}
        if isinstance(x, list | tuple):
            return [walk(v, f"{path}[{i}]") for i, v in enumerate(x)]
        return x

    return walk(doc, ""), bad


def json_text(doc: dict[str, Any]) -> str:
    """Valid JSON of a result document: non-finite numbers become null, and the document's
    ``non_finite`` entry names them (the reason for each null)."""
    clean, bad = json_safe(doc)
    if bad:
        clean["non_finite"] = [*clean.get("non_finite", []), *bad]
    return json.dumps(clean, indent=2, allow_nan=False, default=str) + "\n"


def is_fjm_folder(path: Path) -> bool:
    return (path / MANIFEST).is_file()


LOCK_NAME = ".fjm-lock"
# what fjm wrote into folders whose manifest predates its file list (written before 2026-12)
_LEGACY = re.compile(
    r"^(trace\.h5|metrics\.json|config\.yaml|comparison(_joints)?\.(csv|md)|runs|traces|"
    r"summary\.(csv|md)|results\.csv|sweep\.yaml|tune\.yaml|study\.db|best\.yaml|"
    r"[A-Za-z0-9_.+-]+\.(png|pdf))$"
)


def _sha256(path: Path) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


def _own_files(folder: Path) -> dict[str, dict[str, Any]]:
    """Size and checksum of every file under ``folder`` (its manifest and lock excepted)."""
    out: dict[str, dict[str, Any]] = {}
    for f in sorted(folder.rglob("*")):
        rel = f.relative_to(folder).as_posix()
        if f.is_symlink() or not f.is_file() or rel in (MANIFEST, LOCK_NAME):
            continue
        out[rel] = {"size": f.stat().st_size, "sha256": _sha256(f)}
    return out


def write_manifest(folder: Path, kind: str, files: bool = False) -> None:
    """Mark ``folder`` as fjm's. With ``files``, list every file in it with its size and
    checksum: a cache hit needs them intact, and ``--force`` replaces only those."""
    from fjm_cli import __version__

    doc: dict[str, Any] = {"written_by": "fjm", "kind": kind, "fjm_version": __version__}
    if files:
        doc["files"] = _own_files(folder)
    write_text(folder / MANIFEST, json.dumps(doc, indent=1) + "\n")


def owning_fjm_folder(path: Path) -> Path | None:
    """The nearest folder at or above ``path`` that is fjm's (has a manifest), if any."""
    p = path.resolve()
    for q in [p, *p.parents]:
        if q.is_dir() and is_fjm_folder(q):
            return q
    return None


def owns(owner: Path, path: Path) -> bool:
    """Whether fjm wrote ``path`` inside its folder ``owner`` (the manifest lists it, or, for a
    manifest without a file list, its name is one fjm gives)."""
    doc = read_manifest(owner) or {}
    rel = path.resolve().relative_to(owner.resolve()).as_posix()
    files = doc.get("files")
    return rel in files if isinstance(files, dict) else bool(_LEGACY.match(path.name))


@contextlib.contextmanager
def staged_files(out: Path, force: bool = False) -> Iterator[tuple[Path, list[Path]]]:
    """Stage new files for ``out`` in a temporary folder; the block appends the staged paths
    to the yielded list. They are moved into ``out`` only if none would replace a file that
    fjm did not write there (unless ``force``); else nothing is written. An fjm folder's
    manifest records them."""
    out.mkdir(parents=True, exist_ok=True)
    clean_stale(out, "staged")
    tmp = Path(tempfile.mkdtemp(prefix=_prefix("staged"), suffix=".tmp", dir=out))
    try:
        written: list[Path] = []
        yield tmp, written
        owner = owning_fjm_folder(out)
        dests = [out / p.relative_to(tmp) for p in written]
        clash = [
            str(d)
            for d in dests
            if d.exists() and not force and not (owner is not None and owns(owner, d))
        ]
        if clash:
            raise OutputDirError(
                f"{out}: would replace files fjm did not write ({_listed(clash)}); use --force "
                "to replace them, or choose another --out"
            )
        for p, d in zip(written, dests, strict=True):
            d.parent.mkdir(parents=True, exist_ok=True)
            os.replace(p, d)
        written[:] = dests
        if owner is not None:
            add_to_manifest(owner, dests)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def read_manifest(folder: Path) -> dict[str, Any] | None:
    """The folder's manifest, or None when it has none or it is not fjm's JSON."""
    try:
        doc = json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) and doc.get("written_by") == "fjm" else None


def add_to_manifest(folder: Path, paths: list[Path]) -> None:
    """Record files fjm added to one of its folders (figures drawn later by ``fjm plot``)."""
    doc = read_manifest(folder)
    if doc is None or not isinstance(doc.get("files"), dict):
        return
    for p in paths:
        rel = p.resolve().relative_to(folder.resolve()).as_posix()
        doc["files"][rel] = {"size": p.stat().st_size, "sha256": _sha256(p)}
    write_text(folder / MANIFEST, json.dumps(doc, indent=1) + "\n")


def intact(folder: Path, needed: tuple[str, ...] = ()) -> bool:
    """Whether every file the manifest lists (and each of ``needed``) is there with the size
    and checksum fjm wrote."""
    doc = read_manifest(folder)
    files = doc.get("files") if doc else None
    if not isinstance(files, dict) or not all(n in files for n in needed):
        return False
    for rel, meta in files.items():
        f = folder / rel
        try:
            if not isinstance(meta, dict) or f.stat().st_size != meta.get("size"):
                return False
            if _sha256(f) != meta.get("sha256"):
                return False
        except OSError:
            return False
    return True


def foreign_entries(folder: Path) -> list[str]:
    """What in an fjm folder fjm did not write (files a user added), as relative paths."""
    doc = read_manifest(folder) or {}
    files = doc.get("files")
    found: list[str] = []
    if isinstance(files, dict):
        owned = set(files) | {MANIFEST, LOCK_NAME}
        dirs = {p for rel in owned for p in Path(rel).parents if str(p) != "."}
        for f in sorted(folder.rglob("*")):
            rel = f.relative_to(folder).as_posix()
            if rel in owned or (f.is_dir() and not f.is_symlink() and Path(rel) in dirs):
                continue
            if any(Path(rel).is_relative_to(x) for x in map(Path, found)):
                continue
            found.append(rel + ("/" if f.is_dir() and not f.is_symlink() else ""))
        return found
    for f in sorted(folder.iterdir()):  # a manifest without a file list: fjm's known names
        if f.name not in (MANIFEST, LOCK_NAME) and not _LEGACY.match(f.name):
            found.append(f.name + ("/" if f.is_dir() else ""))
    return found


def _listed(items: list[str], limit: int = 5) -> str:
    more = f" and {len(items) - limit} more" if len(items) > limit else ""
    return ", ".join(items[:limit]) + more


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
        foreign = foreign_entries(path)
        if foreign:
            raise OutputDirError(
                f"{path}: holds files fjm did not write ({_listed(foreign)}); --force replaces "
                "only fjm's own files. Move them out of the folder, or choose another --out"
            )


class FolderLock:
    """An exclusive lock on an output folder that is about to be written, held in a lock file
    beside it (``.NAME.fjm-lock``): a second writer is refused at once, not raced."""

    def __init__(self, target: Path) -> None:
        self.path = target.parent / f".{target.name}{LOCK_NAME}"
        self.target = target
        self.fd: int | None = None

    def __enter__(self) -> FolderLock:
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                raise OutputDirError(
                    f"{self.target}: another fjm command is writing this folder; wait for it "
                    "to finish, or choose another --out"
                ) from None
            try:  # the file may have been unlinked by the previous holder meanwhile
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                self.fd = fd
                return self
            os.close(fd)

    def __exit__(self, *exc: object) -> None:
        if self.fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(self.path)
            os.close(self.fd)
            self.fd = None


@contextlib.contextmanager
def staged_dir(target: str | Path, force: bool = False, kind: str = "run") -> Iterator[Path]:
    """A temporary folder that replaces ``target`` as a whole when the block succeeds.

    The folder is locked against a second writer first. On any error the temporary folder is
    removed and ``target`` is left as it was. The new folder carries the manifest that marks
    it as fjm's and lists the files it holds. A symlinked target is written where it points.
    """
    target = Path(target)
    if target.is_symlink():
        check_target(target)
        target = Path(os.path.realpath(target))
    with FolderLock(target):
        check_output_dir(target, force)
        target.parent.mkdir(parents=True, exist_ok=True)
        clean_stale(target.parent, target.name)
        tmp = Path(tempfile.mkdtemp(prefix=_prefix(target.name), suffix=".tmp", dir=target.parent))
        os.chmod(tmp, 0o777 & ~_umask())
        try:
            yield tmp
            write_manifest(tmp, kind, files=True)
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
