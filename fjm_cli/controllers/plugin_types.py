"""The NamedTuple classes of loaded controller plugins, importable by name.

numba's cache stores each compiled loop under its argument types, and a plugin's types are
classes made when the plugin is loaded (``fjm_cli.controllers.plugin``). Pickled types name
their class by module and name, so the classes live here: a loaded plugin's are registered
under names that carry the hash of its source (an edited plugin gets new names, so no stale
loop is ever loaded), and a name of a plugin not loaded in this process resolves to an empty
placeholder, which lets numba read a cache index that lists other plugins' loops.
"""

from __future__ import annotations

from typing import Any, NamedTuple

_CLASSES: dict[str, type] = {}


def make(name: str, fields: list[tuple[str, type]]) -> type:
    """The class ``name`` with ``fields``, made once per process (a placeholder made first,
    when a cache index was read, is replaced)."""
    cls = _CLASSES.get(name)
    if cls is not None and list(getattr(cls, "__annotations__", {})) == [f for f, _ in fields]:
        return cls
    cls = NamedTuple(name, fields)  # type: ignore[misc]
    cls.__module__ = __name__
    _CLASSES[name] = cls
    return cls


def __getattr__(name: str) -> Any:
    if name.startswith("Plugin"):
        return _CLASSES.get(name) or make(name, [])
    raise AttributeError(name)
