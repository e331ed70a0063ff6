"""How the kernel's functions are compiled and linked (numba compiler pipelines for `jit`).

Numba compiles every function to machine code at the end of its own compile: it links the LLVM
modules of the functions it calls (each already optimised and compiled), optimises the whole again
and generates its machine code. A function therefore costs about its whole call tree, and a kernel
of several layers (the entry, the phases, the force families, the row helpers) optimises the code
of its leaves once per layer above them.

A function compiled for compiled callers only (`jit.jcompile`, `jit.jcall`) is never called through
a pointer of its own, so its machine code is not needed: `DeferredCompiler` lowers it to LLVM IR
(with numba's per-function passes) and stops there (`DeferredLibrary`). A library that calls it
(`FlatteningLibrary`) links its IR and, in its place, the libraries it calls in turn, so an entry
(`jit.jcompile_entry`, `EntryCompiler`) links each deferred function once and optimises and
compiles the whole tree once. A deferred function has no machine code to cache (``cache=False``):
the entry's cache holds the compiled tree, and a process that loads the entry from it compiles
none of its callees.

A process that loads an entry from the cache (`KernelCache`) sets up only what the machine code
needs to run (numba's runtime, NRT), not numba's compiler (its typing and lowering registries, about
0.15 s: a later compile in the process sets them up itself), and leaves the entry's shared LLVM
module (the kernel's: 2.4 MB of bitcode, 0.08 s to parse) unparsed until another library links
against it (`CachedLibrary`). A cache entry that cannot be read is compiled again (and saved over).

This subclasses numba's code library, lowering pass and cache and uses their internals (the list of
linked libraries, the library's LLVM module, numba's result of the lowering, the cache's index and
payload): written against numba 0.68; `FlatteningLibrary` refuses to finalise a library with a
function of this package left unlinked (AssertionError) rather than let LLVM abort the process on a
missing symbol.
"""

from __future__ import annotations

import warnings

from llvmlite import binding as ll
from numba.core import compiler, typed_passes
from numba.core.caching import CompileResultCacheImpl, FunctionCache
from numba.core.codegen import JITCodeLibrary
from numba.core.compiler_machinery import register_pass
from numba.core.runtime import rtsys
from numba._dynfunc import make_function

#: the prefix of the mangled names of this package's functions (`FlatteningLibrary` checks them)
MANGLED_PREFIX = "_ZN7uqdrill"


class FlatteningLibrary(JITCodeLibrary):
    """A numba code library that links a deferred library together with the libraries that one calls
    (once each), instead of its finalised machine code."""

    def __init__(self, codegen, name):
        super().__init__(codegen, name)
        self._linking_libraries = list(self._linking_libraries)  # in link order

    def add_linking_library(self, library):
        if not isinstance(library, DeferredLibrary):
            library._ensure_finalized()  # numba's library: compiled (and self-contained) before it is linked
        if library not in self._linking_libraries:
            self._linking_libraries.append(library)

    def finalize(self):
        self._linking_libraries = self._link_order()
        super().finalize()

    def _link_order(self):
        """Every library of the call tree once, each before the libraries it calls (LLVM links a
        ``linkonce_odr`` function only when the module linked so far refers to it)."""
        order, seen = [], set()

        def visit(lib):
            seen.add(lib)
            for dep in lib._linking_libraries if isinstance(lib, DeferredLibrary) else ():
                if dep not in seen:
                    visit(dep)
            order.append(lib)

        for lib in self._linking_libraries:
            if lib not in seen:
                visit(lib)
        return order[::-1]

    def _verify_declare_only_symbols(self):
        """Numba's check (its own functions), and that every function of this package is linked in: an
        unresolved one would abort the process when the machine code is loaded."""
        super()._verify_declare_only_symbols()
        for fn in self._final_module.functions:
            if fn.is_declaration and fn.name.startswith(MANGLED_PREFIX):
                raise AssertionError(f"{fn.name} not linked into {self.name}")


class DeferredLibrary(FlatteningLibrary):
    """The LLVM IR of a function for compiled callers only: never optimised as a module nor compiled to
    machine code itself; its callers link it (`FlatteningLibrary`)."""

    def _ensure_finalized(self):
        pass

    def finalize(self):
        raise RuntimeError(f"{self.name} is compiled into its callers only (phases.linking)")

    def _get_module_for_linking(self):
        """Its IR, its functions ``linkonce_odr`` (as numba marks a finalised library's), so that every
        entry that links it keeps its own copy."""
        if self._shared_module is None:
            mod = self._final_module.clone()
            for fn in mod.functions:
                if not fn.is_declaration and fn.linkage == ll.Linkage.external:
                    fn.linkage = "linkonce_odr"
            self._shared_module = mod
        return self._shared_module


@register_pass(mutates_CFG=True, analysis_only=False)
class EntryLowering(typed_passes.NativeLowering):
    """Numba's lowering into a `FlatteningLibrary`."""

    _name = "uqdrill_entry_lowering"

    def run_pass(self, state):
        if state.library is None:
            state.library = FlatteningLibrary(state.targetctx.codegen(), state.func_id.func_qualname)
            state.library.enable_object_caching()
        return super().run_pass(state)


@register_pass(mutates_CFG=True, analysis_only=False)
class DeferredLowering(typed_passes.NativeLowering):
    """Numba's lowering into a `DeferredLibrary`, without machine code: the function is registered for
    its compiled callers with an entry point that has no code (`jit.CompiledOnly` refuses calls from
    Python)."""

    _name = "uqdrill_deferred_lowering"

    def run_pass(self, state):
        state.library = library = DeferredLibrary(state.targetctx.codegen(), state.func_id.func_qualname)
        state.flags.no_compile = True  # numba's lowering without the executable
        try:
            super().run_pass(state)
        finally:
            state.flags.no_compile = False
        fndesc, call_helper, _, env = state["cr"]
        cfunc = make_function(fndesc.lookup_module(), fndesc.qualname.split(".")[-1],
                              f"{fndesc.qualname}: compiled into its callers only", 0, env, (library,))
        state.targetctx.insert_user_function(cfunc, fndesc, [library])
        state.reload_init.extend(library._reload_init)
        state["cr"] = compiler._LowerResult(fndesc, call_helper, cfunc=cfunc, env=env)
        return True


def _pipeline(lowering):
    class Pipeline(compiler.CompilerBase):
        def define_pipelines(self):
            pm = compiler.DefaultPassBuilder.define_nopython_pipeline(self.state)
            pm.passes = [(lowering if p is typed_passes.NativeLowering else p, d) for p, d in pm.passes]
            pm.finalize()
            return [pm]

    Pipeline.__name__ = Pipeline.__qualname__ = lowering.__name__.replace("Lowering", "Compiler")
    return Pipeline


#: numba's nopython pipeline with `EntryLowering` (`jit.jcompile_entry`)
EntryCompiler = _pipeline(EntryLowering)
#: numba's nopython pipeline with `DeferredLowering` (`jit.jcompile`, `jit.jcall`)
DeferredCompiler = _pipeline(DeferredLowering)


class CachedLibrary(JITCodeLibrary):
    """A library loaded from the cache (machine code and shared LLVM module, as numba saves it) whose
    shared module is parsed only when another library links it, or a symbol not registered at the
    load is asked for (numba's own load parses it at once)."""

    @classmethod
    def load(cls, codegen, state, names):
        """The library of the cached ``state`` (numba's ``(name, 'object', (object code, bitcode))``), the
        symbols ``names`` registered as defined by it."""
        name, kind, (object_code, shared_bitcode) = state
        assert kind == "object", kind
        self = cls(codegen, name)
        self.enable_object_caching()
        self._set_compiled_object(object_code)
        self._shared_bitcode = shared_bitcode
        self._finalize_final_module()  # the (empty) final module; the engine takes the cached object code
        codegen._engine._defined_symbols.update(names)
        return self

    def _get_module_for_linking(self):
        if self._shared_module is None:
            self._shared_module = ll.parse_bitcode(self._shared_bitcode)
            self._codegen._engine._load_defined_symbols(self._shared_module)  # every symbol it defines
        return self._shared_module

    def get_pointer_to_function(self, name):
        if not self._codegen._engine.is_symbol_defined(name):
            self._get_module_for_linking()
        return super().get_pointer_to_function(name)


class KernelCacheImpl(CompileResultCacheImpl):
    """Numba's cache of a compile result, rebuilt into a `CachedLibrary`."""

    def rebuild(self, target_context, payload):
        libdata, fndesc, env, signature, objectmode, lifted, typeann, reload_init, referenced_envs = payload
        if libdata[1] != "object":
            return super().rebuild(target_context, payload)
        for fn in reload_init or ():  # as numba's CompileResult._rebuild, with the library loaded lazily
            fn()
        names = (fndesc.llvm_cpython_wrapper_name, fndesc.llvm_cfunc_wrapper_name, fndesc.mangled_name)
        library = CachedLibrary.load(target_context.codegen(), libdata, names)
        cfunc = target_context.get_executable(library, fndesc, env)
        cr = compiler.CompileResult(
            target_context=target_context, typing_context=target_context.typing_context, library=library,
            environment=env, entry_point=cfunc, fndesc=fndesc, type_annotation=typeann, signature=signature,
            objectmode=objectmode, lifted=lifted, typing_error=None, call_helper=None, metadata=None,
            reload_init=reload_init, referenced_envs=referenced_envs)
        for e in referenced_envs:
            library.codegen.set_env(e.env_name, e)
        return cr


class KernelCache(FunctionCache):
    """Numba's cache of a kernel function (`cachekey.kernel_cache`), loaded without numba's compiler set-up
    (module docstring); an entry that cannot be read is compiled again."""

    _impl_class = KernelCacheImpl

    def load_overload(self, sig, target_context):
        rtsys.initialize(target_context)  # numba's runtime, which the machine code calls
        if not self._enabled:
            return None
        key = self._index_key(sig, target_context.codegen())
        try:
            data = self._cache_file.load(key)
        except Exception as exc:  # noqa: BLE001 -- a damaged entry (truncated, unpicklable)
            warnings.warn(f"numba cache entry of {self._name} unreadable ({type(exc).__name__}: {exc}); compiling "
                          "it again", RuntimeWarning, stacklevel=2)
            return None
        return None if data is None else self._impl.rebuild(target_context, data)
