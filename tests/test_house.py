"""The house shows its parts (issue 19): the numerical packages import nothing of the experiment
file, the studies, the figures or the command line, and the package has no import circle."""

from __future__ import annotations

import ast
from pathlib import Path

import fjm_cli

ROOT = Path(fjm_cli.__file__).resolve().parent
NUMERICAL = ("core", "plants", "controllers", "loops")
ABOVE = ("io", "sim", "studies", "viz", "cli", "api")


def _module(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, top_level_only: bool) -> set[str]:
    """The fjm_cli modules ``path`` imports (every import statement, also inside functions and
    ``if TYPE_CHECKING``, unless ``top_level_only``)."""
    tree = ast.parse(path.read_text())
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    if top_level_only:  # what runs while the module loads: not function bodies (methods too)
        nodes = _at_load(tree)  # and not `if TYPE_CHECKING:` blocks
    found: set[str] = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("fjm_cli")}
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("fjm_cli"):
            for a in node.names:  # `from fjm_cli.io import config` imports fjm_cli.io.config
                sub = f"{node.module}.{a.name}"
                found.add(sub if (ROOT.parent / sub.replace(".", "/")).exists()
                          or (ROOT.parent / (sub.replace(".", "/") + ".py")).exists()
                          else node.module)  # fmt: skip
    return found


def _type_checking(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING"


def _at_load(node: ast.AST) -> list[ast.AST]:
    """The nodes under ``node`` that run while the module loads: everything but the bodies of
    functions and methods (their decorators and defaults do run) and TYPE_CHECKING blocks."""
    out: list[ast.AST] = []
    for child in ast.iter_child_nodes(node):
        if _type_checking(child):
            continue
        out.append(child)
        if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
            for part in (*getattr(child, "decorator_list", []), child.args):
                out += [part, *_at_load(part)]
        else:
            out += _at_load(child)
    return out


def test_imports_inside_methods_are_not_at_load() -> None:
    tree = ast.parse(
        "import fjm_cli.a\nclass C:\n    import fjm_cli.b\n    def m(self):\n"
        "        import fjm_cli.c\ndef f():\n    import fjm_cli.d\n"
    )
    names = {a.name for n in _at_load(tree) if isinstance(n, ast.Import) for a in n.names}
    assert names == {"fjm_cli.a", "fjm_cli.b"}


def _graph(top_level_only: bool) -> dict[str, set[str]]:
    return {_module(p): _imports(p, top_level_only) for p in ROOT.rglob("*.py")}


def test_the_numerical_packages_import_nothing_above_them() -> None:
    graph = _graph(top_level_only=False)
    wrong = {
        (mod, dep)
        for mod, deps in graph.items()
        if mod.split(".")[1:2] and mod.split(".")[1] in NUMERICAL
        for dep in deps
        if dep == "fjm_cli" or dep.split(".")[1] in ABOVE
    }
    assert not wrong, sorted(wrong)
    assert sum(1 for m in graph if m.split(".")[1:2] and m.split(".")[1] in NUMERICAL) >= 20


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circle_at_module_level() -> None:
    """No module needs another that needs it while both load (imports inside functions,
    there to keep the CLI's start fast, are allowed to point up)."""
    assert _cycles(_graph(top_level_only=True)) == []


def test_the_experiment_file_and_the_trace_form_no_circle() -> None:
    """The circle config -> result -> trace -> config of the flat package is cut, also through
    imports inside functions."""
    graph = _graph(top_level_only=False)
    io = {m: {d for d in deps if d.startswith("fjm_cli.io")} for m, deps in graph.items()
          if m.startswith("fjm_cli.io")}  # fmt: skip
    assert _cycles(io) == []


def test_a_cycle_is_found_when_there_is_one() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
