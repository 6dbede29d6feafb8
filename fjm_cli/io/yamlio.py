"""Safe YAML for experiment files: bounded size, nodes and depth; no implicit dates or
sexagesimals; a dumper whose output reads back as the same values.
"""

from __future__ import annotations

import re
import typing
from typing import Any

import yaml


class ExperimentError(ValueError):
    """Invalid experiment input; the message names the file, the field path and the reason."""


MAX_FILE_BYTES = 1 << 20  # an experiment or overlay file is at most 1 MiB


MAX_NODES = 100_000  # YAML nodes after expanding aliases (a 1 KB alias bomb expands to 1e9)


MAX_DEPTH = 64  # nesting of mappings and sequences


_INT, _FLOAT = "tag:yaml.org,2002:int", "tag:yaml.org,2002:float"


_TIMESTAMP = "tag:yaml.org,2002:timestamp"


_SEXAGESIMAL = "tag:fjm,2026:sexagesimal"


class _Loader(yaml.SafeLoader):
    """SafeLoader with YAML 1.2 numbers (1e-4 is a float; 1:30 is refused, not 90) and no
    implicit dates (2026-12-16 is text) that refuses duplicate keys instead of keeping the
    last one."""

    yaml_implicit_resolvers: typing.ClassVar = {
        first: [(tag, rx) for tag, rx in resolvers if tag not in (_INT, _FLOAT, _TIMESTAMP)]
        for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
    }

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        if isinstance(node, yaml.MappingNode):
            self.flatten_mapping(node)
            seen: set[Any] = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=deep)
                try:
                    dup = key in seen
                    seen.add(key)
                except TypeError:
                    continue  # unhashable keys are refused by the constructor itself
                if dup:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {str(key)[:40]!r}", key_node.start_mark
                    )
        return super().construct_mapping(node, deep)


def _refuse_sexagesimal(loader: _Loader, node: yaml.Node) -> Any:
    raise yaml.constructor.ConstructorError(
        None,
        None,
        f"{node.value!r} is a YAML 1.1 base-60 number; write the value in plain decimal "
        "(or quote it if it is text)",
        node.start_mark,
    )


_Loader.add_implicit_resolver(
    _INT,
    re.compile(r"^(?:[-+]?(?:0|[1-9][0-9_]*)|[-+]?0x[0-9a-fA-F_]+|[-+]?0o[0-7_]+)$"),
    list("-+0123456789"),
)


_Loader.add_implicit_resolver(
    _FLOAT,
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |[-+]?\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


_Loader.add_implicit_resolver(
    _SEXAGESIMAL,
    re.compile(r"^[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+(?:\.[0-9_]*)?$"),
    list("-+0123456789"),
)


_Loader.add_constructor(_SEXAGESIMAL, _refuse_sexagesimal)


class YAMLTooLarge(yaml.YAMLError):
    """Input that would expand beyond MAX_NODES or nest deeper than MAX_DEPTH, or that PyYAML
    cannot construct."""

    def __init__(self, problem: str, mark: Any = None) -> None:
        super().__init__(problem)
        self.problem, self.problem_mark = problem, mark


def _check_size(text: str) -> None:
    """Walk the event stream (not recursive, nothing built) and refuse input whose nodes,
    counting every alias expansion, exceed MAX_NODES, or that nests deeper than MAX_DEPTH."""
    sizes: dict[str, int] = {}  # expanded size of each anchored node
    stack: list[list[Any]] = []  # [anchor, expanded size so far] per open collection
    total = 0
    for ev in yaml.parse(text, Loader=_Loader):
        grow = 0
        if isinstance(ev, yaml.AliasEvent):
            grow = sizes.get(ev.anchor, 1)
        elif isinstance(ev, yaml.ScalarEvent):
            grow = 1
            if ev.anchor:
                sizes[ev.anchor] = 1
        elif isinstance(ev, yaml.MappingStartEvent | yaml.SequenceStartEvent):
            if len(stack) >= MAX_DEPTH:
                raise YAMLTooLarge(f"nested deeper than {MAX_DEPTH} levels", ev.start_mark)
            total += 1
            stack.append([ev.anchor, 1])
        elif isinstance(ev, yaml.MappingEndEvent | yaml.SequenceEndEvent):
            anchor, n = stack.pop()
            if anchor:
                sizes[anchor] = n
            if stack:
                stack[-1][1] += n
        if grow:
            total += grow
            if stack:
                stack[-1][1] += grow
        if total > MAX_NODES:
            raise YAMLTooLarge(
                f"expands to more than {MAX_NODES} values (aliases counted as expanded)",
                getattr(ev, "start_mark", None),
            )


def load_yaml(text: str) -> Any:
    """Parse YAML safely: size-checked first, then a SafeLoader subclass (no arbitrary objects)."""
    _check_size(text)
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.YAMLError:
        raise
    except (ValueError, TypeError, AttributeError, OverflowError, IndexError) as err:
        # PyYAML's own constructors fail this way on tagged junk (!!timestamp foo, !!float x)
        raise YAMLTooLarge(f"a value cannot be read ({type(err).__name__})") from None


class _Dumper(yaml.SafeDumper):
    """SafeDumper that knows _Loader's numbers: a string that _Loader would read as a number
    (``1e5``, ``0o17``) is quoted, so every file fjm writes reads back to the same data."""

    yaml_implicit_resolvers: typing.ClassVar = {
        k: [
            *_Loader.yaml_implicit_resolvers.get(k, []),
            *yaml.SafeDumper.yaml_implicit_resolvers.get(k, []),
        ]
        for k in {*_Loader.yaml_implicit_resolvers, *yaml.SafeDumper.yaml_implicit_resolvers}
    }  # what either reads as other than text is quoted (1e5, 0o17 and YAML 1.1's 2026-12-16)


def dump_yaml(data: Any) -> str:
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=None)
