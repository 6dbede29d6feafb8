"""The folder of fjm's numba cache, named by a hash of the core sources, without importing
numba (so that a command can tell whether a first compile lies ahead before it loads numba).

numba's cache checks only the file that defines a function, so a loop cached from an old
version of a module it calls would run stale code. Key the cache on every core source: the
cache lives in a folder named by a hash of numba's version and every module of the numerical
packages (CORE_PACKAGES: all that compiled code may import), so any edit of one of them
compiles afresh. The folder is FJM_CACHE_DIR, else NUMBA_CACHE_DIR, else ~/.cache/fjm. A
plugin's own source keys its compiled type (fjm_cli.controllers.plugin_types).
"""

import functools
import hashlib
import os
from importlib import metadata
from pathlib import Path

CORE_PACKAGES = ("core", "plants", "controllers", "loops")


def core_sources() -> list[Path]:
    """Every source file of the numerical packages, in a fixed order."""
    root = Path(__file__).resolve().parent.parent
    return sorted(p for pkg in CORE_PACKAGES for p in (root / pkg).rglob("*.py"))


@functools.cache
def _numba_version() -> str:
    try:
        return metadata.version("numba")
    except metadata.PackageNotFoundError:  # pragma: no cover (numba without its metadata)
        import numba

        return numba.__version__


def core_digest() -> str:
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256(_numba_version().encode())
    for path in core_sources():
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    base = os.environ.get("FJM_CACHE_DIR") or os.environ.get("NUMBA_CACHE_DIR")
    root = Path(base) if base else Path.home() / ".cache" / "fjm"
    return root / f"numba-{core_digest()}"
