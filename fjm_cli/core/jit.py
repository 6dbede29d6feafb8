"""The one compilation policy for the numerical core.

``error_model="numpy"`` drops Python's zero-division checks: inf/nan propagate and are caught
as divergence. No fast-math: results keep strict IEEE semantics (no FMA contraction, which
would make the low digits depend on the processor).
"""

import copy
import functools
import os
import threading
import warnings

import numba
import numba.core.event
from numba.core import sigutils
from numba.core.compiler_lock import global_compiler_lock
from numba.core.errors import NumbaIRAssumptionWarning
from numba.core.registry import CPUDispatcher

from fjm_cli.core.cache_key import cache_dir

# the cache folder, keyed on every core source (fjm_cli.core.cache_key)
numba.config.CACHE_DIR = str(cache_dir())
# inlining the controller into the loop trips a pedantic SSA check; the code is correct
warnings.filterwarnings("ignore", category=NumbaIRAssumptionWarning)

# whether this numba is one that fjm's changes to its internals (``Dispatcher`` and the patches
# below) were checked on: 0.59-0.68 (tests/test_jit.py, on 0.68.1 and, in CI's floors, 0.59.1);
# on others numba's own code runs, slower and with the same bits
NUMBA_CHECKED = (0, 59) <= numba.version_info[:2] <= (0, 68)

# .depth: how many of fjm's compiles this thread is inside; .callee: the function compiled for
# compiled callers only, in the innermost of them (None at depth 0)
_compiling = threading.local()


class Dispatcher(CPUDispatcher):
    """numba's dispatcher, building a function's CPython wrapper only when Python calls it.

    numba wraps every compiled function twice by default, for calls from Python (unboxing each
    argument, every array of a NamedTuple too) and from C; each wrapper is lowered, optimised
    and emitted, although fjm calls most of its functions from compiled code only, and none
    from C (``no_cfunc_wrapper``). So a compile that another compile asks for (a callee, typed
    inside its caller) builds neither, and a compile that Python asks for (the loops, or any
    function called from Python) builds the CPython wrapper, compiling the function again if
    its signature was compiled or cached for compiled callers only; that one is cached. A
    wrapperless overload never enters numba's dispatch table, whose entries Python calls
    directly (their pointer would be null): a Python call with its types reaches ``compile``.
    The wrappers only call the function: the loop's machine code was the same (``run_steps``
    of the paper's and the chain's CNN, names aside), a few record functions' differed, and
    five configs' runs hashed the same before and after. Measured in fresh caches, both
    wrappers together: 0.3-1.0 s (5-13 %) of each scalar kind's first compile, up to 11 % of
    a batched loop's (docs/speed.md, "Wrappers only where called")."""

    def compile(self, sig):
        if not NUMBA_CHECKED:
            return super().compile(sig)
        depth = getattr(_compiling, "depth", 0)
        _compiling.depth = depth + 1
        try:
            with global_compiler_lock:  # the target options are read under it
                self.targetoptions["no_cpython_wrapper"] = depth > 0
                outer = getattr(_compiling, "callee", None)
                _compiling.callee = self.py_func if depth > 0 else None  # _callees_linked_only
                try:
                    entry = super().compile(sig)
                finally:
                    del self.targetoptions["no_cpython_wrapper"]
                    _compiling.callee = outer
                return self._with_wrapper(sig) if depth == 0 else entry
        finally:
            _compiling.depth = depth

    def add_overload(self, cres) -> None:
        if not NUMBA_CHECKED or cres.objectmode or _has_wrapper(cres):
            super().add_overload(cres)
        else:  # for compiled callers only: typing finds it here, Python calls compile
            self.overloads[tuple(cres.signature.args)] = cres

    def _with_wrapper(self, sig):
        """The entry point of ``sig`` for Python, compiled again if it has no wrapper."""
        args, return_type = sigutils.normalize_signature(sig)
        cres = self.overloads[tuple(args)]
        if cres.objectmode or _has_wrapper(cres):
            return cres.entry_point
        details = {"dispatcher": self, "args": args, "return_type": return_type}
        with numba.core.event.trigger_event("numba:compile", data=details):
            cres = self._compiler.compile(tuple(args), return_type)
            self.add_overload(cres)
        self._cache.save_overload(sig, cres)
        return cres.entry_point


def _has_wrapper(cres) -> bool:
    return cres.library.get_pointer_to_function(cres.fndesc.llvm_cpython_wrapper_name) != 0


def _njit(**options):
    """numba's ``njit(**options)`` (its target options as numba 0.59-0.68's decorator sets
    them), with fjm's ``Dispatcher``."""
    cache = options.pop("cache", False)
    options = {**options, "nopython": True, "boundscheck": None}

    def decorate(fn):
        if numba.config.DISABLE_JIT:
            return fn
        disp = Dispatcher(py_func=fn, locals={}, targetoptions=dict(options))
        if cache:
            disp.enable_caching()
        return disp

    return decorate


# No function here is taken as a C callback or a first-class function value, so none needs the
# C wrapper (``Dispatcher``).
OPTIONS = {"cache": True, "error_model": "numpy", "no_cfunc_wrapper": True}
jit = _njit(**OPTIONS)


class _OneCopy:
    """The ``copy`` module as ``inline_ir``'s ``copy_ir`` sees it (``_cheap_scope_copies``).

    ``inline_ir`` copies the callee's IR twice: once to inline (it mutates that copy), and once
    more, before any change, as an "unmutated copy" that it returns first and that each of its
    callers in numba 0.59-0.68 drops (``typed_passes.InlineOverloads``,
    ``untyped_passes.InlineInlinables``: ``_, _, _, new_blocks = ...``). The second copy is of
    the first's blocks, so here a block this object made is handed back as it is; every other
    object is deep-copied as before. The inlined IR is the same object for object, and its
    copying took 7 % of a chain kind's compile."""

    copy = staticmethod(copy.copy)

    def __init__(self) -> None:
        self._made: dict[int, object] = {}  # id -> block, kept alive so that ids stay unique

    def deepcopy(self, x, memo=None):
        if id(x) in self._made:
            return x
        out = copy.deepcopy(x, memo)
        self._made[id(out)] = out
        return out


@functools.cache  # once per process
def _cheap_scope_copies() -> None:
    """Take the quadratic copy out of numba's IR inlining (``InlineWorker.inline_ir``, as in
    numba 0.59-0.68; ``tests/test_jit.py`` checks it on 0.68.1 and, in CI's floors, 0.59.1).

    ``inline_ir`` deep-copies the callee's IR one block at a time, and each block's copy
    deep-copies the function's ``Scope``, which holds every variable: blocks times variables new
    ``Var`` objects per inlined call, nested calls again. That took half of the batched loop's
    compile time (cProfile: 85 of 125 s, in ``copy.deepcopy``). Inside ``inline_ir`` the copied
    scope only lists the callee's variable names and takes the inlined names; the blocks are then
    given the caller's scope. So while ``inline_ir`` runs, a scope is copied as a new map of the
    same ``Var`` objects: the inlined IR (names, statements, order) is the same, and so are the
    machine code and the bits. The batched loop then compiled in 27 s instead of 86 s."""
    from collections import defaultdict

    from numba.core import inline_closurecall, ir

    if not NUMBA_CHECKED:
        return
    worker = inline_closurecall.InlineWorker
    if getattr(worker.inline_ir, "_fjm_cheap", False) or hasattr(ir.Scope, "__deepcopy__"):
        return
    original = worker.inline_ir

    def scope_copy(self: ir.Scope, memo: dict) -> ir.Scope:
        out = ir.Scope.__new__(ir.Scope)
        memo[id(self)] = out
        out.__dict__.update(self.__dict__)
        out.localvars = ir.VarMap()
        out.localvars._con = dict(self.localvars._con)
        out.redefined = defaultdict(int, self.redefined)
        out.var_redefinitions = defaultdict(set)
        for name, versions in self.var_redefinitions.items():
            out.var_redefinitions[name] = set(versions)
        return out

    def inline_ir(self, *args, **kwargs):
        if "__deepcopy__" in ir.Scope.__dict__:  # already inside one (not seen in numba 0.68)
            return original(self, *args, **kwargs)
        ir.Scope.__deepcopy__ = scope_copy
        inline_closurecall.copy = _OneCopy()
        try:
            return original(self, *args, **kwargs)
        finally:
            del ir.Scope.__deepcopy__
            inline_closurecall.copy = copy

    inline_ir._fjm_cheap = True
    inline_ir._fjm_original = original
    worker.inline_ir = inline_ir


@functools.cache  # once per process
def _inline_overloads_typed_once() -> None:
    """Type fjm's always-inlined overloads without compiling them first (numba 0.59-0.68's
    ``_OverloadFunctionTemplate``; ``tests/test_jit.py`` checks it).

    To inline an overload (``inline="always"``: the control and record dispatch of
    ``controllers.dispatch`` and ``controllers.chain``), numba first compiles its
    implementation in full, LLVM and machine code included, only to learn the folded argument
    types (``get_call_template``, kept for ``numba.literally``), then types the same IR again
    and inlines that typed IR. The compiled copy is never called. For fjm's own overloads the
    folding is done alone here; the typed IR that is inlined is numba's, so the loops, their
    machine code and their bits are the same. A plugin's control inlines through these
    overloads too; ``literally`` in one would fail to compile, with numba's own message.
    ``FJM_NUMBA_INLINE_OVERLOADS=1`` keeps numba's way (the cache does not tell the two apart:
    they give the same bits)."""
    if os.environ.get("FJM_NUMBA_INLINE_OVERLOADS") == "1":
        return
    if not NUMBA_CHECKED:
        return
    from numba.core import types
    from numba.core.typing import templates

    class Unchecked(templates.AbstractTemplate):
        """Stands in for the compiled implementation's call template: numba's
        ``_build_impl`` calls it and drops the result, and ``generic`` uses only the folded
        argument types (for an inlined overload)."""

        def generic(self, args, kws):
            return templates.signature(types.none, *args)

    template = templates._OverloadFunctionTemplate
    if getattr(template._get_jit_decorator, "_fjm_typed_once", False):
        return
    original = template._get_jit_decorator

    def get_jit_decorator(self):
        jitter = original(self)
        ours = getattr(self._overload_func, "__module__", "").startswith("fjm_cli.")
        if not (ours and self._inline.is_always_inline):
            return jitter

        def typed_once(**options):
            decorate = jitter(**options)

            def make(pyfunc):
                disp = decorate(pyfunc)

                def fold_only(args, kws, compiler=disp._compiler):
                    pysig, folded = compiler.fold_argument_types(args, kws)
                    return Unchecked, pysig, folded, {}

                disp.get_call_template = fold_only
                return disp

            return make

        return typed_once

    get_jit_decorator._fjm_typed_once = True
    get_jit_decorator._fjm_original = original
    template._get_jit_decorator = get_jit_decorator


# the compile flags that numba's untyped passes read (0.59-0.68: the pipeline's definition,
# untyped_passes, inline_closurecall and ir_utils), but for enable_ssa, which
# run_untyped_passes sets, and those of lifted with-blocks (transforms)
_UNTYPED_FLAGS = (
    "no_rewrites", "auto_parallel", "enable_looplift", "enable_pyobject", "force_pyobject",
    "dbg_extend_lifetimes",
)  # fmt: skip


# what _untyped_callees_once keeps: key -> (the function, its untyped IR)
UNTYPED_KEPT: dict[tuple, tuple] = {}


@functools.cache
def _has_with(function) -> bool:
    import dis

    return any("WITH" in ins.opname for ins in dis.get_instructions(function))


@functools.cache  # once per process
def _untyped_callees_once() -> None:
    """Run numba's untyped pipeline on an always-inlined function once per process, not once
    per call site (numba 0.59-0.68's ``InlineWorker.inline_function``; ``tests/test_jit.py``
    checks it).

    To inline a function at numba-IR level (``jit_inline``), numba translates its bytecode and
    runs the untyped passes over it, the inlining of its own callees included, at every call
    site, then hands the result to ``inline_ir``, which copies it before changing anything (as
    numba itself relies on for overloads, whose IR it keeps and inlines many times). The
    chain's model-neural kind did that 79 times for 23 functions, 1.5 s of its compile. Here
    the IR is kept per function, and for the same flags that those passes read
    (``_UNTYPED_FLAGS``), locals and pipeline; a call site that finds it sets on its caller's
    flags what the pipeline would (``enable_ssa``, off). A function with a ``with`` block
    (lifted with other flags) takes numba's own way. Each site still gets its own copy; the
    sites share one function identity, so the inlined variables' names differ from numba's,
    but the statements, the machine code and the bits are the same (docs/speed.md)."""
    if not NUMBA_CHECKED:
        return
    from numba.core import inline_closurecall

    worker = inline_closurecall.InlineWorker
    if getattr(worker.inline_function, "_fjm_once", False):
        return
    original = worker.inline_function
    kept = UNTYPED_KEPT

    def inline_function(self, caller_ir, block, i, function, arg_typs=None):
        if self.flags is None or _has_with(function):  # (with-lifting reads more flags)
            return original(self, caller_ir, block, i, function, arg_typs)
        key = (
            # (numba makes a target context per set of flags; only with-lifting reads it)
            id(function), id(self.typingctx), type(self.targetctx), type(self.pipeline),
            repr(sorted((self.locals or {}).items())),
            repr([getattr(self.flags, name) for name in _UNTYPED_FLAGS]),
        )  # fmt: skip
        found = kept.get(key)
        if found is None:
            callee_ir = self.run_untyped_passes(function)
            kept[key] = (function, callee_ir)  # the function is kept alive: its id stays its own
        else:
            callee_ir = found[1]
            self.flags.enable_ssa = False  # as run_untyped_passes leaves its caller's flags
        freevars = function.__code__.co_freevars
        return self.inline_ir(caller_ir, block, i, callee_ir, freevars, arg_typs=arg_typs)

    inline_function._fjm_once = True
    inline_function._fjm_original = original
    worker.inline_function = inline_function


@functools.cache  # once per process
def _quick_flags() -> None:
    """numba's compile flags read in one pass when they are hashed or compared (numba
    0.59-0.68's ``TargetConfig.values``; ``tests/test_jit.py`` checks it).

    Typing a call to an overload looks its implementation up under a key that holds the
    current flags (``templates._get_impl``), and hashing or comparing them builds ``values()``:
    each of some 40 options read through its property. The chain's model-neural kind did that
    90,000 times in a first compile, 0.4 s. Here the same dict is the options' defaults updated
    with the values set (what each property returns), so every hash, comparison and cache hit
    is as before."""
    if not NUMBA_CHECKED:
        return
    from numba.core import targetconfig

    config = targetconfig.TargetConfig
    if getattr(config.values, "_fjm_quick", False):
        return
    original = config.values
    defaults: dict[type, dict] = {}

    def values(self) -> dict:
        base = defaults.get(type(self))
        if base is None:
            base = defaults[type(self)] = {k: o.default for k, o in self.options.items()}
        out = dict(base)
        out.update(self._values)
        # a value set for a name that is not an option (never in numba): numba's own way
        return out if len(out) == len(base) else original(self)

    values._fjm_quick = True
    values._fjm_original = original
    config.values = values


# the compiled functions optimised once (their numba library's name): the batched loops,
# named BATCH_LOOP_NAME and BATCH_LOOP_NAME_<family>_<law> (fjm_cli.loops.batched.batch_loops)
BATCH_LOOP_NAME = "batch_run"


def one_pipeline(name: str) -> bool:
    """Whether numba's library ``name`` is a batched loop's, optimised once."""
    return name == BATCH_LOOP_NAME or name.startswith(BATCH_LOOP_NAME + "_")


@functools.cache  # once per process
def _one_optimisation_pipeline() -> None:
    """Optimise the batched loops once, not twice (numba 0.59-0.68's ``CPUCodeLibrary``;
    ``tests/test_jit.py`` checks it).

    numba runs LLVM's function simplification pipeline at O3 on each function of a library as
    it is added (``_optimize_functions``, on numba's raw IR), and then the per-module O3
    pipeline on the linked module, which runs the same simplification again inside its
    inliner, and the vectorisers. On the raw IR of the batched loops the first run is the dear
    one: the batched chain loop spent 11.4 s in it, 7.1 s of them in SROA on its 3,499 allocas,
    against 3.1 s for the whole module pipeline after it (LLVM's pass timings). For the
    libraries that ``one_pipeline`` names, the module pipeline does that work alone. Without
    fast-math no LLVM pass may change a floating-point result, so the bits are the same (a
    batch still equals its points' scalar runs, which keep numba's pipeline:
    tests/test_batch.py, and tests/test_jit.py in a fresh cache); the machine code differs, and
    the batches ran within the noise of numba's build or faster (docs/speed.md). The scalar
    loops keep numba's two runs: without the first, the chain's PD ran 1.5x slower.
    ``FJM_LLVM_FUNCTION_PASSES=1`` keeps numba's own for every function (the cache does not
    tell the two builds apart: they give the same bits)."""
    if os.environ.get("FJM_LLVM_FUNCTION_PASSES") == "1":
        return
    if not NUMBA_CHECKED:
        return
    from numba.core import codegen

    library = codegen.CPUCodeLibrary
    if getattr(library._optimize_functions, "_fjm_once", False):
        return
    original = library._optimize_functions

    def optimize_functions(self, ll_module) -> None:
        if not one_pipeline(self.name):
            return original(self, ll_module)
        # what numba's does besides the function passes: the layout the module pipeline needs
        ll_module.data_layout = self._codegen._data_layout

    optimize_functions._fjm_once = True
    optimize_functions._fjm_original = original
    library._optimize_functions = optimize_functions


# how _callees_linked_only serialises a callee's library in numba's cache: its IR for linking
LINK_ONLY = "fjm-link"


@functools.cache  # once per process
def _callees_linked_only() -> None:
    """Neither module passes nor machine code of its own for a function compiled for compiled
    callers only (numba 0.59-0.68's ``CPUCodeLibrary``; ``tests/test_jit.py`` checks it).

    numba finalises each compiled function's library on its own: it runs LLVM's module passes
    over it, adds it to its JIT, which emits the function's machine code, and caches that
    object code beside the IR. A caller never calls that code: it links the callee's IR into
    its own module (``_get_module_for_linking``) and runs the module passes again over the
    whole, where LLVM inlines the callee or emits it once more; and fjm's ``Dispatcher`` gives
    such a callee no Python wrapper, so nothing else calls it either. The callees' module
    passes and machine code took 12-25 % of a kind's first compile (0.9 s and 0.9 s of the
    chain's model-neural kind, 0.65 s and 0.7 s of the paper's). So the library of a function
    that ``Dispatcher`` compiles for compiled callers (``_compiling.callee``) keeps numba's
    function passes, run as each module is added, and is then marked finalised without its
    module passes and without entering the JIT; it is cached as its IR for linking
    (``LINK_ONLY``), which a load reads back the same way. A batched loop's part
    (``one_pipeline``: no function passes) keeps its module passes. The callers' module passes
    now start from the callees' IR after the function passes, where numba's started from the
    IR that the JIT's emission had left (it changes it in place: code generation prepares it,
    strength reduction, address sinking). So the loops' machine code differs; the bits cannot
    (no fast-math: no LLVM pass may change a floating-point result), and the loops ran as fast
    or faster (docs/speed.md). A callee's environment pointer (``set_env``, read by a
    ``print``, say) is set by the first library that defines it in the JIT, a caller, as when
    numba loads a caller from its cache. A Python call of such a function compiles it again
    with its wrapper (``Dispatcher._with_wrapper``). ``FJM_CALLEE_MACHINE_CODE=1`` keeps
    numba's way for new compiles (the cache does not tell the two apart: they give the same
    bits); loads of ``LINK_ONLY`` entries work either way."""
    if not NUMBA_CHECKED:
        return
    import llvmlite.binding as ll
    from numba.core import codegen, typed_passes
    from numba.core.environment import lookup_environment

    library = codegen.CPUCodeLibrary
    if getattr(library._finalize_final_module, "_fjm_linked", False):
        return
    finalize_original = library._finalize_final_module
    optimize_original = library._optimize_final_module
    serialize_original = library.serialize_using_object_code
    unserialize_original = library._unserialize.__func__
    set_env_original = codegen.JITCPUCodegen.set_env
    lowering_original = typed_passes.NativeLowering.run_pass
    mark = os.environ.get("FJM_CALLEE_MACHINE_CODE") != "1"

    def run_pass(self, state) -> bool:
        if mark and state.func_id.func is getattr(_compiling, "callee", None):
            if state.library is None:  # made here as numba's run_pass would (0.59-0.68)
                state.library = state.targetctx.codegen().create_library(
                    state.func_id.func_qualname
                )
                state.library.enable_object_caching()
            state.library._fjm_link_only = True
        return lowering_original(self, state)

    def optimize_final_module(self) -> None:
        if not getattr(self, "_fjm_link_only", False) or one_pipeline(self.name):
            optimize_original(self)

    def finalize_final_module(self) -> None:
        if not getattr(self, "_fjm_link_only", False):
            finalize_original(self)
            if not isinstance(self._codegen, codegen.JITCPUCodegen):
                return
            # the environments of linked callees that never entered the JIT
            for gv in self._final_module.global_variables:
                env = lookup_environment(gv.name) if gv.name.startswith("_ZN08NumbaEnv") else None
                if env is not None:
                    self._codegen.set_env(gv.name, env)
            return
        # numba's checks, without the JIT
        self._finalize_dynamic_globals()
        self._verify_declare_only_symbols()
        self._finalized = True

    def serialize_using_object_code(self) -> tuple:
        if not getattr(self, "_fjm_link_only", False):
            return serialize_original(self)
        self._ensure_finalized()
        return (self.name, LINK_ONLY, self._get_module_for_linking().as_bitcode())

    def unserialize(cls, codegen, state):
        name, kind, data = state
        if kind != LINK_ONLY:
            return unserialize_original(cls, codegen, state)
        self = codegen.create_library(name)
        self._final_module = self._shared_module = ll.parse_bitcode(data)
        self._fjm_link_only = True
        self._finalize_final_module()
        return self

    def set_env(self, env_name: str, env) -> None:
        if self._engine.get_global_value_address(env_name):
            set_env_original(self, env_name, env)
        # else: a callee's, in no library of the JIT yet; the caller that links it sets it

    finalize_final_module._fjm_linked = True
    finalize_final_module._fjm_original = finalize_original
    typed_passes.NativeLowering.run_pass = run_pass
    library.serialize_using_object_code = serialize_using_object_code
    library._unserialize = classmethod(unserialize)
    codegen.JITCPUCodegen.set_env = set_env
    library._optimize_final_module = optimize_final_module
    library._finalize_final_module = finalize_final_module


_callees_linked_only()  # now: a cache load of a callee may come before any compile


class _OnFirstCompile(numba.core.event.Listener):
    """Installs ``_cheap_scope_copies``, ``_untyped_callees_once``, ``_quick_flags``,
    ``_inline_overloads_typed_once`` and ``_one_optimisation_pipeline`` when numba first
    compiles (its "numba:compile" event fires on a cache miss only): importing numba's inliner
    costs some 50 ms, which a run that loads everything from the cache need not pay."""

    def on_start(self, event: numba.core.event.Event) -> None:
        _cheap_scope_copies()
        _untyped_callees_once()
        _quick_flags()
        _inline_overloads_typed_once()
        _one_optimisation_pipeline()

    def on_end(self, event: numba.core.event.Event) -> None:
        pass


numba.core.event.register("numba:compile", _OnFirstCompile())

# For the closed-loop right-hand side, called four times per RK4 step: inlined at numba-IR level
# into its callers (the loop ran about 30 % faster than with a call, measured with jit_loop
# below too), at the price of a longer first compilation.
jit_inline = _njit(**OPTIONS, inline="always")

# For small functions called from many places (the sine, core.trig): compiled once per signature
# and cached like ``jit``, and inlined by LLVM (``alwaysinline``) where ``jit_inline`` copies
# the function's IR into every caller, where numba types it again.
jit_llvm_inline = _njit(**OPTIONS, forceinline=True)

# The RK4 loop (loops.rk4._run_steps) and everything it calls: compiled without numba's
# reference-counted memory management (NRT). Arrays then come in without a meminfo and no call
# in the loop touches an atomic reference count; with NRT those counts took about 60 % of the
# loop's time (perf, measured), even with the right-hand side inlined. The price: nothing called
# from the loop may allocate (no np.empty, no lists: numba refuses to compile them here); its
# scratch arrays come from Python. ``_nrt`` is a private numba option, so a test checks that the
# loop gives bit-identical results to the same source compiled with NRT.
# Should a numba release drop the option, the loop falls back to the NRT build (slower, same bits).
# ``nogil``: the loop runs without the interpreter lock, so that a trace's chunks are compressed
# beside it (fjm_cli.io.chunks) and a progress bar redraws while it runs.
try:
    from numba.core.cpu import CPUTargetOptions

    _HAS_NRT_OPTION = hasattr(CPUTargetOptions, "_nrt")
except ImportError:
    _HAS_NRT_OPTION = False
jit_loop = (
    _njit(**OPTIONS, _nrt=False, nogil=True) if _HAS_NRT_OPTION else _njit(**OPTIONS, nogil=True)
)


def loop_flags():
    """numba's compile flags of a ``jit_loop`` function. A callee compiled inside it inherits
    some of them (numba's ConfigStack: ``nrt``, ``fastmath``, ``error_model``, ``forceinline``),
    so a callee compiled outside any loop for one (``fjm_cli.sim.precompile``) compiles under
    these; with NRT it would differ, and numba's cache, whose key holds no flags, would hand
    that version to the loop."""
    from numba.core import compiler

    disp = jit_loop(lambda: None)
    flags = compiler.Flags()
    disp.targetdescr.options.parse_as_flags(flags, disp.targetoptions)
    return flags


# The batched loop (fjm_cli.loops.batched) vectorises across sweep points only when LLVM knows that
# its arrays do not overlap; numba can say so with the private ``noalias`` flag (its parallel
# backend sets it for the kernels it generates), which marks every array pointer of the
# function noalias. The batched loop's arrays are separate allocations by construction
# (``batch.run_batch``). Measured: 1.7x faster with it, the same bits. Without the flag (a
# numba that drops it) the batched loop compiles as jit_loop, slower but the same bits.
try:
    from numba.core.compiler import Flags
    from numba.core.cpu import CPUTargetOptions
    from numba.core.options import TargetOptions

    if isinstance(getattr(Flags, "noalias", None), property) and _HAS_NRT_OPTION:
        if not hasattr(CPUTargetOptions, "noalias"):
            CPUTargetOptions.noalias = TargetOptions.Mapping("noalias")
        HAS_NOALIAS = True
    else:
        HAS_NOALIAS = False
except ImportError:
    HAS_NOALIAS = False
jit_batch = _njit(**OPTIONS, _nrt=False, noalias=True) if HAS_NOALIAS else jit_loop


def jit_batch_part(fn):
    """A part of the batched loops compiled on its own, once for every loop that calls it (a
    family's plant, which each law's loop would otherwise inline and compile again): like the
    loops, with LLVM told that its arrays do not overlap, and optimised once (its numba name
    starts with BATCH_LOOP_NAME). The call costs one per stage and batch, not per point."""
    fn.__qualname__ = f"{BATCH_LOOP_NAME}_part_{fn.__name__}"
    return jit_batch(fn)
