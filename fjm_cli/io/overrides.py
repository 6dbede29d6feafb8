"""``--set`` and ``--param`` paths: parsing ``a.b.c=value``, checking the path against the
experiment's schema, and applying it.
"""

from __future__ import annotations

import difflib
import json
import types
import typing
from typing import Any

import yaml
from pydantic import (
    BaseModel,
)

from fjm_cli.io.controller_models import (
    ChebyshevConfig,
    RBFConfig,
)
from fjm_cli.io.experiment import Experiment
from fjm_cli.io.kinds import MODELS
from fjm_cli.io.models import (
    ChainPlantConfig,
    MultisineReference,
    PlantConfig,
    SineReference,
)
from fjm_cli.io.yamlio import (
    ExperimentError,
    load_yaml,
)

_UNIONS: dict[str, dict[str, type[BaseModel]]] = {
    "plant": {"single-link": PlantConfig, "chain": ChainPlantConfig},
    "reference": {"sine": SineReference, "multisine": MultisineReference},
    "controller": MODELS,
    "controller.approximator": {"chebyshev": ChebyshevConfig, "rbf": RBFConfig},
}


Schema = type[BaseModel] | tuple[str, Any] | None  # a section, ("list", item annotation), a leaf


def _candidates(ann: Any) -> list[Any]:
    """The models and list annotations a field annotation allows, in order."""
    origin = typing.get_origin(ann)
    if origin is typing.Annotated:
        return _candidates(typing.get_args(ann)[0])
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return [ann]
    if origin in (list, dict):
        return [ann]
    if origin in (typing.Union, types.UnionType):
        return [c for a in typing.get_args(ann) for c in _candidates(a)]
    return []


def _kind_of(model: type[BaseModel]) -> Any:
    f = model.model_fields.get("kind")
    args = typing.get_args(f.annotation) if f is not None else ()
    return args[0] if args else None


def _resolve(ann: Any, node: Any) -> Schema:
    """What a field annotated ``ann`` holds, given its current data ``node``: the model of
    the node's kind (the first, default one without a kind), or a list."""
    cands = _candidates(ann)
    lists = [c for c in cands if typing.get_origin(c) is list]
    dicts = [c for c in cands if typing.get_origin(c) is dict]
    models = [c for c in cands if c not in lists and c not in dicts]
    if lists and (isinstance(node, list) or not models):
        return ("list", typing.get_args(lists[0])[0])
    if dicts and not models:  # a mapping of free keys (a plugin's params): any name
        return ("dict", typing.get_args(dicts[0])[1])
    if not models:
        return None
    kind = node.get("kind") if isinstance(node, dict) else None
    return next((m for m in models if _kind_of(m) == kind), models[0])


def _is_index(key: str) -> bool:
    """A list index as typed: ASCII digits only (``'²'.isdigit()`` is True)."""
    return key.isascii() and key.isdigit()


def _schema_at(path: list[str], data: Any) -> tuple[Schema, Any]:
    """The schema at ``path`` and the data there (None where absent)."""
    schema: Schema = Experiment
    node: Any = data
    for key in path:
        if isinstance(schema, tuple) and schema[0] == "dict":
            node = node.get(key) if isinstance(node, dict) else None
            schema = _resolve(schema[1], node)
            continue
        if isinstance(schema, tuple):
            if not (isinstance(node, list) and _is_index(key) and int(key) < len(node)):
                return None, None
            node = node[int(key)]
            schema = _resolve(schema[1], node)
            continue
        field = schema.model_fields.get(key) if schema is not None else None
        if field is None:
            return None, None
        node = node.get(key) if isinstance(node, dict) else None
        schema = _resolve(field.annotation, node)
    return schema, node


def is_int_field(path: list[str] | tuple[str, ...], data: dict[str, Any]) -> bool:
    """Whether the leaf at ``path`` is a whole number (order, nodes, record_every, seeds)."""
    parent, _ = _schema_at(list(path[:-1]), data)
    if isinstance(parent, tuple) and parent[0] == "dict":
        return False  # a plugin checks its own whole-number parameters
    if isinstance(parent, tuple):
        ann = parent[1]
    elif isinstance(parent, type) and path and path[-1] in parent.model_fields:
        ann = parent.model_fields[path[-1]].annotation
    else:
        return False
    while typing.get_origin(ann) is typing.Annotated:
        ann = typing.get_args(ann)[0]
    if typing.get_origin(ann) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(ann) if a is not type(None)]
        ann = args[0] if len(args) == 1 else None
        while typing.get_origin(ann) is typing.Annotated:
            ann = typing.get_args(ann)[0]
    return ann is int


def _model_at(path: list[str], data: dict[str, Any]) -> type[BaseModel] | None:
    """The pydantic model that describes the mapping at ``path`` (for the current kinds)."""
    schema, _ = _schema_at(path, data)
    return schema if isinstance(schema, type) else None


def valid_keys(prefix: list[str], data: dict[str, Any]) -> list[str]:
    """The fields of the section at ``prefix``, or the indices of the list there."""
    schema, node = _schema_at(prefix, data)
    if isinstance(schema, tuple) and schema[0] == "dict":
        return [str(k) for k in node] if isinstance(node, dict) else []
    if isinstance(schema, tuple):
        return [str(i) for i in range(len(node))] if isinstance(node, list) else []
    return list(schema.model_fields) if schema is not None else []


def _all_paths(data: dict[str, Any]) -> list[str]:
    out: list[str] = []

    def walk(prefix: list[str]) -> None:
        for k in valid_keys(prefix, data):
            p = [*prefix, k]
            out.append(".".join(p))
            if _schema_at(p, data)[0] is not None:
                walk(p)

    walk([])
    return out


def parse_override(text: str) -> tuple[list[str], Any]:
    if "=" not in text:
        raise ExperimentError(f"--set {text!r}: expected PATH=VALUE, e.g. controller.gains.k1=2.0")
    path, _, raw = text.partition("=")
    keys = [k for k in path.strip().split(".")]
    if not path.strip() or any(not k for k in keys):
        raise ExperimentError(f"--set {text!r}: empty path component")
    try:
        value = load_yaml(raw) if raw.strip() else None
    except yaml.YAMLError as err:
        raise ExperimentError(f"--set {text!r}: value is not valid YAML ({err})") from None
    return keys, value


def set_path(data: dict[str, Any], keys: list[str], value: Any, source: str, text: str) -> None:
    """Set ``data[keys...] = value`` after checking the path against the schema."""
    for i, key in enumerate(keys):
        schema, node = _schema_at(keys[:i], data)
        if isinstance(schema, tuple) and schema[0] == "dict":  # free keys; the model checks
            continue
        if isinstance(schema, tuple):  # a list: the key must index an item
            where, prefix = ".".join(keys[: i + 1]), ".".join(keys[:i])
            items = len(node) if isinstance(node, list) else 0
            if not _is_index(key) or int(key) >= items:
                what = "is not a list index" if not _is_index(key) else "is out of range"
                has = f"it has items 0..{items - 1}" if items else "it has no items here"
                raise ExperimentError(
                    f"{source}: --set {text!r}: {where}: {key!r} {what} ({prefix} is a list; "
                    f"{has}; set the whole list with --set {prefix}=[...])"
                )
            continue
        allowed = valid_keys(keys[:i], data)
        if key not in allowed:
            where = ".".join(keys[: i + 1])
            near = difflib.get_close_matches(where, _all_paths(data), n=3, cutoff=0.5)
            if not near:
                near = [".".join([*keys[:i], k]) for k in allowed][:6]
            hint = f"; did you mean {', '.join(near)}?" if near else ""
            raise ExperimentError(f"{source}: --set {text!r}: unknown field {where}{hint}")
    node: Any = data
    for key in keys[:-1]:
        if isinstance(node, list):
            if not isinstance(node[int(key)], dict | list):
                node[int(key)] = {}  # an item that is not a section yet becomes one
            node = node[int(key)]
            continue
        nxt = node.get(key)
        if not isinstance(nxt, dict | list):
            nxt = {}
            node[key] = nxt
        node = nxt
    if isinstance(node, list):
        node[int(keys[-1])] = value
        return
    node[keys[-1]] = value
    dotted_parent = ".".join(keys[:-1])
    if keys[-1] == "kind" and dotted_parent in _UNIONS and isinstance(value, str):
        # Switching the kind keeps only the fields the new kind has (rbf has no `order`).
        model = _UNIONS[dotted_parent].get(value)
        if model is not None:
            for k in list(node):
                if k not in model.model_fields:
                    del node[k]


def apply_overrides(data: dict[str, Any], overrides: list[str], source: str) -> dict[str, Any]:
    out = json.loads(json.dumps(data, default=str)) if overrides else data
    for text in overrides:
        keys, value = parse_override(text)
        set_path(out, keys, value, source, text)
    return out
