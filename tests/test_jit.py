"""Compiled code never runs stale: numba's cache is keyed on every core source."""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from numba import njit

from fjm_cli.core import cache_key
from fjm_cli.core import jit as _jit

PACKAGE = Path(_jit.__file__).resolve().parent.parent


def test_every_module_that_compiles_is_in_the_cache_key():
    keyed = set(cache_key.core_sources())
    assert keyed and all(p.suffix == ".py" for p in keyed)
    compiling = set()
    for f in PACKAGE.rglob("*.py"):
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module == "fjm_cli.core.jit":
                compiling.add(f.resolve())
            if isinstance(node, ast.ImportFrom) and node.module == "numba.extending":
                compiling.add(f.resolve())
    assert compiling, "no module compiles: the test looks in the wrong place"
    assert compiling <= keyed, sorted(str(p) for p in compiling - keyed)


def test_editing_a_core_file_in_a_copy_changes_the_result(tmp_path):
    """In a copy of the package: run, set the weight law (in backstepping.py, which the loop
    only calls) to zero, run again with the same cache folder: the weights must stay zero."""
    shutil.copytree(PACKAGE, tmp_path / "fjm_cli", ignore=shutil.ignore_patterns("__pycache__"))
    env = {**os.environ, "PYTHONPATH": str(tmp_path), "FJM_CACHE_DIR": str(tmp_path / "cache")}
    code = (
        "from fjm_cli.sim.simulation import simulate\n"
        "r = simulate({'simulation': {'duration': 0.05, 'steady_state_from': 0.0}})\n"
        "import fjm_cli; print(fjm_cli.__file__); print(r['W1_norm'][-1])"
    )

    def run() -> tuple[str, float]:
        out = subprocess.run(
            [sys.executable, "-c", code],
            env=env,
            cwd=tmp_path,
            capture_output=True,
            text=True,
            check=True,
        )
        where, norm = out.stdout.split()
        return where, float(norm)

    where, before = run()
    assert where.startswith(str(tmp_path)) and before > 0
    law = tmp_path / "fjm_cli" / "controllers" / "backstepping.py"
    text = law.read_text()
    assert "return gamma * (phi_j * e_next - leak * W_j)" in text
    law.write_text(text.replace("return gamma * (phi_j", "return 0.0 * gamma * (phi_j"))
    assert run()[1] == 0.0
    assert len(list((tmp_path / "cache").iterdir())) == 2  # one cache folder per source state


# --- numba's IR inlining without its quadratic copy (core.jit._cheap_scope_copies) ------------


@njit(inline="always")
def _leaf(x, k):
    s = 0.0
    for i in range(k):
        if x > i:
            s += x - i
        elif x < -i:
            s -= x + i
        else:
            s += 0.5 * x
    return s


@njit(inline="always")
def _middle(x, k):
    a = _leaf(x, k)
    b = _leaf(-x, k + 1) if a > 0.0 else _leaf(2.0 * x, k)
    while b > 10.0:
        b *= 0.5
    return a + b


def _outer(x):
    """An outer function with nested IR-inlined helpers of many blocks (branches, loops)."""
    return _middle(x, 3) - _middle(0.5 * x, 4) + _leaf(x, 2)


def _typed_ir(fn, names: bool = False) -> str:
    """The typed numba IR of ``fn``'s one compilation as text: block labels by rank and
    numba's per-compile unique ids and addresses removed (they differ between compilations);
    with ``names``, the variables renamed in the order of their first assignment instead."""
    import re

    from numba.core import ir

    ann = fn.overloads[fn.signatures[0]].type_annotation
    rank = {label: i for i, label in enumerate(sorted(ann.blocks))}
    lines = []
    for label in sorted(ann.blocks):
        lines.append(f"block {rank[label]}")
        for st in ann.blocks[label].body:
            if isinstance(st, ir.Jump):
                lines.append(f"jump {rank[st.target]}")
            elif isinstance(st, ir.Branch):
                lines.append(f"branch {st.cond} {rank[st.truebr]} {rank[st.falsebr]}")
            elif isinstance(st, ir.Assign):
                lines.append(f"{st} :: {ann.typemap[st.target.name]}")
            else:
                lines.append(str(st))
    text = re.sub(r"0x[0-9a-f]+", "0x", "\n".join(lines))
    if names:
        return _canonical(text)
    return re.sub(r"_v\d+_", "_v_", re.sub(r"\$\d+", "$", text))


def _compiled(cheap: bool):
    """(the typed IR of _outer as text, its value at 1.7), compiled afresh with the patched
    or numba's own ``inline_ir``."""
    from numba.core import inline_closurecall

    _jit._cheap_scope_copies()  # as on the first compile of the process (idempotent)
    # each compile inlines from scratch (core.jit._untyped_callees_once would otherwise reuse
    # the untyped IR of a compile before it, and skip its nested inlining)
    _jit.UNTYPED_KEPT.clear()
    worker = inline_closurecall.InlineWorker
    patched = worker.inline_ir
    assert getattr(patched, "_fjm_cheap", False), (
        "fjm_cli.core.jit did not install its scope copy: a numba it was not checked on? "
        "Check inline_ir's copies against _cheap_scope_copies, then widen its version range"
    )
    if not cheap:
        worker.inline_ir = patched._fjm_original
    try:
        fn = njit(_outer)
        value = fn(1.7)
    finally:
        worker.inline_ir = patched
    return _typed_ir(fn), value


def test_the_cheap_scope_copy_gives_the_same_ir_as_numbas_own():
    """The same inlined names, statements and order, so the same machine code and bits."""
    from numba.core import ir

    with_patch, v1 = _compiled(True)
    without, v2 = _compiled(False)
    assert "_leaf" in with_patch and with_patch.count("block ") > 20
    assert with_patch == without
    assert v1 == v2
    assert not hasattr(ir.Scope, "__deepcopy__"), "the scope copy leaked out of inline_ir"


def test_the_cheap_scope_copy_makes_fewer_variables():
    """numba's own inline_ir copies the whole scope once per callee block (blocks x variables
    Var objects); the patched one about one per variable use. Counted, not timed."""
    from numba.core import ir

    counts = {}
    init = ir.Var.__init__

    def counting(self, *args, **kwargs):
        counts["n"] = counts.get("n", 0) + 1
        init(self, *args, **kwargs)

    for cheap in (True, False):
        counts["n"] = 0
        ir.Var.__init__ = counting
        try:
            _compiled(cheap)
        finally:
            ir.Var.__init__ = init
        counts[cheap] = counts["n"]
    assert counts[True] * 3 < counts[False], counts


def test_inline_ir_deep_copies_each_callee_block_once():
    """numba's own inline_ir deep-copies the callee's blocks twice, the second time only for
    a snapshot that its callers drop; the patched one once (``core.jit._OneCopy``), with the
    same IR (the test above). Counted, not timed."""
    import copy

    from numba.core import ir

    counts = {}
    deepcopy = copy.deepcopy

    def counting(x, memo=None, *rest):
        if isinstance(x, ir.Block):
            counts["n"] += 1
        return deepcopy(x, memo, *rest)

    for cheap in (True, False):
        counts["n"] = 0
        copy.deepcopy = counting
        try:
            _compiled(cheap)
        finally:
            copy.deepcopy = deepcopy
        counts[cheap] = counts["n"]
    assert counts[True] > 20 and 2 * counts[True] == counts[False], counts


def _canonical(text: str) -> str:
    """``text`` with every assigned variable renamed by its order of first assignment."""
    import re

    names: dict[str, str] = {}
    for line in text.splitlines():
        m = re.match(r"([^\s=]+) = ", line)
        if m and m.group(1) not in names:
            names[m.group(1)] = f"v{len(names)}"
    pattern = "|".join(re.escape(n) for n in sorted(names, key=len, reverse=True))
    return re.sub(rf"(?<![\w.$])({pattern})(?![\w.$])", lambda m: names[m.group(1)], text)


def test_an_inlined_function_runs_the_untyped_passes_once():
    """``core.jit._untyped_callees_once``: numba's untyped pipeline runs once per inlined
    function, not once per call site, and the typed IR is numba's own statement for statement
    (the variables' names differ: the call sites share one function identity)."""
    from numba.core import inline_closurecall

    _jit._cheap_scope_copies()
    _jit._untyped_callees_once()
    worker = inline_closurecall.InlineWorker
    patched = worker.inline_function
    assert getattr(patched, "_fjm_once", False), "a numba fjm was not checked on?"
    runs = worker.run_untyped_passes
    out = {}
    for once in (True, False):
        called: list[str] = []

        def counting(self, func, enable_ssa=False, called=called):
            called.append(func.__name__)
            return runs(self, func, enable_ssa)

        worker.run_untyped_passes = counting
        _jit.UNTYPED_KEPT.clear()  # the tests above inlined the same functions
        if not once:
            worker.inline_function = patched._fjm_original
        try:
            fn = njit(_outer)
            value = fn(1.7)
            out[once] = (_typed_ir(fn, names=True), value, sorted(called))
        finally:
            worker.inline_function = patched
            worker.run_untyped_passes = runs
    (text, value, called), (own_text, own_value, own_called) = out[True], out[False]
    assert called == ["_leaf", "_middle"], called
    assert len(own_called) > len(called) and set(own_called) == set(called), own_called
    assert text.count("block ") > 20 and "_leaf" in _typed_ir(fn)
    assert text == own_text
    assert value == own_value


def test_quick_flags_hash_and_compare_as_numbas_own():
    """``core.jit._quick_flags``: ``values()`` of numba's compile flags is the same dict as
    numba's own, so hashes, comparisons and the overload cache's hits are the same."""
    from numba.core import compiler, targetconfig

    _jit._quick_flags()  # as on the first compile of the process (idempotent)
    values = targetconfig.TargetConfig.values
    assert getattr(values, "_fjm_quick", False), "a numba fjm was not checked on?"
    own = values._fjm_original
    loop = _jit.loop_flags()
    changed = compiler.Flags()
    changed.nrt = True
    changed.error_model = "python"
    samples = [compiler.Flags(), loop, changed, compiler.Flags(loop)]
    for flags in samples:
        assert flags.values() == own(flags)
        assert list(flags.values()) == list(own(flags))  # the same order too
        assert hash(flags) == hash(tuple(sorted(own(flags))))
    assert loop == compiler.Flags(loop) and loop != changed and compiler.Flags() != changed


def test_the_scope_copy_is_installed_by_the_first_compile_only():
    """A run that loads everything from the cache does not import numba's inliner; the first
    compile installs the cheap copy before its pipeline runs."""
    code = (
        "import sys\n"
        "import fjm_cli.core.jit\n"
        "from numba import njit\n"
        "print('numba.core.inline_closurecall' in sys.modules)\n"
        "njit(lambda x: x + 1)(1)\n"
        "from numba.core.inline_closurecall import InlineWorker\n"
        "print(getattr(InlineWorker.inline_ir, '_fjm_cheap', False))\n"
        "from numba.core.codegen import CPUCodeLibrary as L\n"
        "print(getattr(L._optimize_functions, '_fjm_once', False))\n"
        "from numba.core.targetconfig import TargetConfig as C\n"
        "print(getattr(C.values, '_fjm_quick', False))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True", "True", "True"], out.stdout + out.stderr


def test_the_batched_loop_alone_is_optimised_once(tmp_path):
    """In a fresh cache: numba's function passes run for the scalar loop and its callees and
    not for the batched loop (``_one_optimisation_pipeline``), and the batch still gives each
    point's scalar metrics bit for bit (as tests/test_batch.py checks on many drawn cases)."""
    code = (
        "import json\n"
        "from numba.core import codegen\n"
        "from fjm_cli.core import jit\n"
        "ran = set()\n"
        "own = codegen.CPUCodeLibrary._optimize_functions\n"
        "def passes(self, m):\n"
        "    ran.add(self.name)\n"
        "    return own(self, m)\n"
        "codegen.CPUCodeLibrary._optimize_functions = passes\n"
        "made = set()\n"
        "own_finalize = codegen.CPUCodeLibrary.finalize\n"
        "def finalize(self):\n"
        "    made.add(self.name)\n"
        "    return own_finalize(self)\n"
        "codegen.CPUCodeLibrary.finalize = finalize\n"
        "jit._one_optimisation_pipeline()\n"
        "from fjm_cli.io.config import validate\n"
        "from fjm_cli.sim.batch import run_batch\n"
        "from fjm_cli.sim.simulation import simulate\n"
        "sim = {'dt': 1e-3, 'duration': 0.05, 'steady_state_from': 0.0}\n"
        "exps = [validate({'name': f'p{k}', 'simulation': sim,\n"
        "                  'controller': {'gains': {'k1': k}}}) for k in (1.0, 2.0)]\n"
        "batch = run_batch(exps)\n"
        "alone = [simulate(e, record=False).metrics for e in exps]\n"
        "print(json.dumps([sorted(ran), sorted(made), batch == alone]))\n"
    )
    env = {**os.environ, "FJM_CACHE_DIR": str(tmp_path)}
    env.pop("FJM_LLVM_FUNCTION_PASSES", None)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True, timeout=600)  # fmt: skip
    ran, made, same = json.loads(out.stdout.strip().splitlines()[-1])
    assert "run_steps" in ran, ran  # the scalar loop kept numba's function passes
    # the paper CNN's batched loop was compiled, without them, and no other batched loop was
    assert [n for n in made if _jit.one_pipeline(n)] == ["batch_run_link_neural"], made
    assert not [n for n in ran if _jit.one_pipeline(n)], ran
    assert same, "the batch's metrics differ from the scalar runs'"


def test_inlined_overloads_are_typed_once_with_numbas_bits_and_the_sine_inlined(tmp_path):
    """In fresh caches: with ``_inline_overloads_typed_once`` the controller dispatch's
    implementations are never compiled on their own (numba compiles each first when it
    inlines it), the run gives the bits of numba's own way, and LLVM inlined ``fsin`` and
    ``fsincos`` into the loop (``jit_llvm_inline``): the loop calls no function of core.trig."""
    code = (
        "import gc, hashlib, json\n"
        "import numba.core.event as ev\n"
        "import numpy as np\n"
        "made = []\n"
        "class L(ev.Listener):\n"
        "    def on_start(self, e):\n"
        "        made.append(e.data['dispatcher'].py_func.__qualname__)\n"
        "    def on_end(self, e):\n"
        "        pass\n"
        "ev.register('numba:compile', L())\n"
        "from fjm_cli.sim.simulation import simulate\n"
        "r = simulate({'simulation': {'duration': 0.05, 'steady_state_from': 0.0}})\n"
        "h = hashlib.sha256(json.dumps(r.metrics, sort_keys=True, default=str).encode())\n"
        "for k in sorted(r.signals):\n"
        "    h.update(np.ascontiguousarray(r.signals[k]).tobytes())\n"
        "from numba.core.registry import CPUDispatcher\n"
        "loops = [d for d in gc.get_objects() if isinstance(d, CPUDispatcher)\n"
        "         and d.py_func.__name__ == 'run_steps' and d.signatures]\n"
        "ll = loops[0].inspect_llvm(loops[0].signatures[0])\n"
        "calls = [ln for ln in ll.splitlines() if 'call' in ln and '4core4trig' in ln]\n"
        "print(json.dumps([made, h.hexdigest(), len(calls)]))\n"
    )

    def run(own: bool) -> tuple[list[str], str, int]:
        env = {**os.environ, "FJM_CACHE_DIR": str(tmp_path / ("own" if own else "fjm"))}
        # no helper process (fjm_cli.sim.precompile): on a busy machine it compiled fsin
        # into the cache before this process reached it, and the check below missed it
        env["FJM_PRECOMPILE"] = "0"
        env.pop("FJM_NUMBA_INLINE_OVERLOADS", None)
        if own:
            env["FJM_NUMBA_INLINE_OVERLOADS"] = "1"
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                             text=True, check=True, timeout=600)  # fmt: skip
        made, digest, calls = json.loads(out.stdout.strip().splitlines()[-1])
        return made, digest, calls

    made, digest, calls = run(own=False)
    own_made, own_digest, _ = run(own=True)
    impls = [n for n in made if n.startswith(("_control_impl", "_record_impl"))]
    own_impls = [n for n in own_made if n.startswith(("_control_impl", "_record_impl"))]
    assert own_impls, "numba's own way compiles the implementations: the check looks wrong"
    assert not impls, impls
    assert "run_steps" in made and "fsin" in made, made  # compiled here, not loaded
    assert digest == own_digest, "typing the overloads once changed the run's bits"
    assert calls == 0, "the loop calls core.trig: LLVM did not inline fsin or fsincos"


_WRAPPER_MODULE = """
from fjm_cli.core.jit import jit

@jit
def inner(x):
    return 3.0 * x + 1.0

@jit
def outer(x):
    return inner(x) * 2.0

@jit
def outer2(x):
    return inner(x) - 1.0
"""


def _wrapper_run(tmp_path: Path, calls: str) -> list:
    code = (
        "import json, sys\n"
        f"sys.path.insert(0, {str(tmp_path)!r})\n"
        "import numba.core.event as ev\n"
        "made = []\n"
        "class L(ev.Listener):\n"
        "    def on_start(self, e):\n"
        "        made.append(e.data['dispatcher'].py_func.__name__)\n"
        "    def on_end(self, e):\n"
        "        pass\n"
        "ev.register('numba:compile', L())\n"
        "from fjm_cli.core import jit as J\n"
        "import wrapmod as m\n"
        "def wrapped(f):\n"
        "    return J._has_wrapper(f.overloads[f.signatures[0]])\n"
        "out = []\n"
        f"for name in {calls!r}.split():\n"
        "    f = getattr(m, name)\n"
        "    out.append([name, f(2.0), wrapped(m.inner), list(made)])\n"
        "print(json.dumps(out))\n"
    )
    env = {**os.environ, "FJM_CACHE_DIR": str(tmp_path / "cache")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=300, check=False)  # fmt: skip
    assert out.returncode == 0, (out.returncode, out.stderr[-2000:])  # -11: a null entry point
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_callee_gets_its_cpython_wrapper_only_when_python_calls_it(tmp_path):
    """``jit.Dispatcher``: ``inner``, compiled for its compiled caller, has no CPython wrapper;
    a Python call then compiles it again with one and gives the right value, both in the
    process that compiled it and in one that loads the wrapperless version from the cache
    (where numba's own dispatcher would call a null pointer and crash), and a new caller
    links the wrapperless callee from the cache."""
    assert _jit.NUMBA_CHECKED, (
        "a numba release Dispatcher was not checked on: check its compile and add_overload "
        "against numba's Dispatcher, then widen NUMBA_CHECKED"
    )
    (tmp_path / "wrapmod.py").write_text(_WRAPPER_MODULE)
    first = _wrapper_run(tmp_path, "outer inner")
    assert first[0] == ["outer", 14.0, False, ["outer", "inner"]], first
    assert first[1] == ["inner", 7.0, True, ["outer", "inner", "inner"]], first
    # a fresh cache: only the caller runs, so the cache holds the wrapperless inner
    shutil.rmtree(tmp_path / "cache")
    assert _wrapper_run(tmp_path, "outer")[0][2] is False
    again = _wrapper_run(tmp_path, "inner outer")
    assert again[0] == ["inner", 7.0, True, ["inner"]], again  # loaded wrapperless, compiled
    assert again[1] == ["outer", 14.0, True, ["inner"]], again  # outer from the cache
    assert _wrapper_run(tmp_path, "inner")[0] == ["inner", 7.0, True, []]  # cached with it
    # a new caller of a wrapperless callee from the cache links it without compiling it
    shutil.rmtree(tmp_path / "cache")
    assert _wrapper_run(tmp_path, "outer")[0][2] is False
    assert _wrapper_run(tmp_path, "outer2")[0] == ["outer2", 6.0, False, ["outer2"]]


# --- no machine code for a callee of compiled callers (core.jit._callees_linked_only) ---------

_LINK_MODULE = """
from fjm_cli.core.jit import jit

@jit
def inner(x):
    s = 0.0
    for i in range(5):
        s += (x + i) * (x - i)
    return s

@jit
def noisy(x):
    print("noisy", x)  # reads the function's environment
    return x + 1.0

@jit
def outer(x):
    return inner(x) * 2.0 + noisy(x)

@jit
def outer2(x):
    return inner(x) - noisy(x)
"""


def _link_run(tmp_path: Path, call: str, numbas_way: bool = False) -> dict:
    code = (
        "import json, sys\n"
        f"sys.path.insert(0, {str(tmp_path)!r})\n"
        "from numba.core import codegen\n"
        "from fjm_cli.core import jit as J\n"
        "added, kinds = [], {}\n"
        "own_add = codegen.JITCPUCodegen._add_module\n"
        "def add(self, module):\n"
        "    added.append(module.name)\n"
        "    return own_add(self, module)\n"
        "codegen.JITCPUCodegen._add_module = add\n"
        "own_serialize = codegen.CPUCodeLibrary.serialize_using_object_code\n"
        "def serialize(self):\n"
        "    out = own_serialize(self)\n"
        "    kinds[out[0]] = out[1]\n"
        "    return out\n"
        "codegen.CPUCodeLibrary.serialize_using_object_code = serialize\n"
        "import linkmod as m\n"
        f"f = m.{call}\n"
        "value = f(2.0)\n"
        "def optimised(f):  # LLVM's module passes ran on its library (the pass timings)\n"
        "    return any(name.startswith('Module passes (full')\n"
        "               for cres in f.overloads.values()\n"
        "               for name, _ in cres.library.recorded_timings)\n"
        "optimised = [n for n in ('inner', 'noisy', 'outer') if optimised(getattr(m, n))]\n"
        "print(json.dumps({'value': value, 'added': added, 'kinds': kinds,\n"
        "                  'optimised': optimised}))\n"
    )
    env = {**os.environ, "FJM_CACHE_DIR": str(tmp_path / "cache"), "FJM_PRECOMPILE": "0",
           "NUMBA_LLVM_PASS_TIMINGS": "1"}  # fmt: skip
    env.pop("FJM_CALLEE_MACHINE_CODE", None)
    if numbas_way:
        env["FJM_CALLEE_MACHINE_CODE"] = "1"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=300, check=False)  # fmt: skip
    assert out.returncode == 0, (out.returncode, out.stderr[-2000:])
    lines = out.stdout.strip().splitlines()
    return {**json.loads(lines[-1]), "printed": lines[:-1]}


def test_a_callee_of_compiled_callers_gets_no_machine_code(tmp_path):
    """In fresh caches: the callees ``inner`` and ``noisy`` get no module passes of their own,
    never enter numba's JIT and are cached as their IR for linking, where numba's way
    (``FJM_CALLEE_MACHINE_CODE=1``) optimises each module, emits and caches their machine
    code; the caller's value and print are the same; a new caller links them from the cache;
    and ``noisy``'s print, which reads its numba environment, works from a fresh compile,
    from the cache and in that new caller."""
    assert _jit.NUMBA_CHECKED, "a numba release _callees_linked_only was not checked on"
    from numba.core.codegen import CPUCodeLibrary

    assert CPUCodeLibrary._finalize_final_module._fjm_linked  # installed as core.jit is imported
    (tmp_path / "linkmod.py").write_text(_LINK_MODULE)
    expected = 2.0 * sum((2.0 + i) * (2.0 - i) for i in range(5)) + 3.0
    numbas = _link_run(tmp_path, "outer", numbas_way=True)
    shutil.rmtree(tmp_path / "cache")
    ours = _link_run(tmp_path, "outer")
    for run in (numbas, ours):
        assert run["value"] == expected and run["printed"] == ["noisy 2.0"], run
    assert set(numbas["added"]) == {"nrt", "inner", "noisy", "outer"}, numbas["added"]
    assert set(ours["added"]) == {"nrt", "outer"}, ours["added"]  # (nrt: numba's runtime)
    assert numbas["optimised"] == ["inner", "noisy", "outer"], numbas["optimised"]
    assert ours["optimised"] == ["outer"], ours["optimised"]
    assert numbas["kinds"] == {"inner": "object", "noisy": "object", "outer": "object"}
    assert ours["kinds"] == {"inner": _jit.LINK_ONLY, "noisy": _jit.LINK_ONLY, "outer": "object"}
    # from the cache: the caller loads, and a new caller links the callees' cached IR
    again = _link_run(tmp_path, "outer")
    assert again["value"] == expected and again["printed"] == ["noisy 2.0"], again
    assert again["kinds"] == {}, again  # nothing compiled
    new = _link_run(tmp_path, "outer2")
    assert new["value"] == sum((2.0 + i) * (2.0 - i) for i in range(5)) - 3.0, new
    assert new["printed"] == ["noisy 2.0"] and new["kinds"] == {"outer2": "object"}, new
