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

This subclasses numba's code library and lowering pass and uses their internals (the list of linked
libraries, the library's LLVM module, numba's result of the lowering): written against numba 0.68;
`FlatteningLibrary` refuses to finalise a library with a function of this package left unlinked
(AssertionError) rather than let LLVM abort the process on a missing symbol.
"""

from __future__ import annotations

from llvmlite import binding as ll
from numba.core import compiler, typed_passes
from numba.core.codegen import JITCodeLibrary
from numba.core.compiler_machinery import register_pass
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
