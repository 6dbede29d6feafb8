"""Optional dependencies (the extras of pyproject.toml): one line that names the extra to
install, in the form that fits how fjm was installed (a source checkout or a wheel)."""

from __future__ import annotations

import importlib
from pathlib import Path
from types import ModuleType

DISTRIBUTION = "fjm-cli"


class MissingExtraError(ImportError):
    """An optional dependency is not installed; the message says how to install it."""


def install_hint(extra: str) -> str:
    """``pip install -e '.[extra]'`` in fjm's own source checkout (an editable install),
    else ``pip install 'fjm-cli[extra]'``."""
    root = Path(__file__).resolve().parents[2]
    if (root / "pyproject.toml").is_file() and (root / "fjm_cli").is_dir():
        return f"pip install -e '.[{extra}]' in {root}"
    return f"pip install '{DISTRIBUTION}[{extra}]'"


def need(module: str, extra: str, what: str) -> ModuleType:
    """``module`` imported, or a MissingExtraError: ``what`` needs it, and how to get it."""
    try:
        return importlib.import_module(module)
    except ImportError as err:
        missing = err.name or module
        raise MissingExtraError(
            f"{what} needs {missing}, which is not installed: {install_hint(extra)}"
        ) from None
