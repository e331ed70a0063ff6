"""The compiler of the kernel, and the plain functions it compiles (the pvlib `jcompile` pattern).

`jcompile` is the decorator of every kernel function (``numba.njit``), `jcall` of the
functions that allocate nothing and run often: the phases that take the contract's groups, and
helpers such as those of the Woodbury update (compiled once, called, without reference counting), `jinline` of the small phases inlined into their caller, `jcompile_entry` of
the few called from Python too (``numba.njit(cache=True)``). The
force laws (`uqdrill.physics.forces.laws`) and the step control (`uqdrill.physics.integrate.control`)
are written as plain Python and compiled here, under the same names: the NumPy twin
(`uqdrill.physics.integrate.reference`) calls the same functions from their own modules,
uncompiled.

The cache of every compiled entry lives in a directory named by the hash of the kernel's
sources (`cachekey`): numba alone checks a function against its own file only, and would load a
caller compiled against a callee that has changed since.

Compile time (a fresh numba cache compiles the kernel once per installation; docs/performance.md):
a function compiled for compiled callers only (`jcompile`) gets no CPython and C entry points,
which unpack every argument (~0.4 s of compile each for a function taking the contract's groups).
A phase inlined into its caller (`jinline`) is typed, lowered and optimised again at every call
site, with the groups' reference counts around it; the large phases are therefore compiled once
and called (`jcall`). Numba links the machine-independent code of every callee into each compiled
caller and optimises it again there, so each compiled function would cost about its whole call
tree: the functions for compiled callers only are lowered to LLVM IR and never compiled to machine
code themselves (`linking`: the entries link their IR, once each, and optimise the tree once), and
the kernel has one compiled entry (`newmark.kernel`).
"""

from __future__ import annotations

from numba import njit, types
from numba.core.registry import CPUDispatcher

from .. import control
from ...forces import laws
from ...rom import operators
from .cachekey import LINKING, compile_lock, kernel_cache
# the compile options of the kinds of function: with `linking` (on the numba versions it was written
# against, `cachekey.LINKING`), the compiled-only functions are linked into their entry as IR and have no
# cache of their own; elsewhere, or with UQDRILL_NUMBA_LINKING=0, numba's own pipelines compile and cache
# each function
if LINKING:
    from . import linking

    _COMPILED_ONLY = dict(pipeline_class=linking.DeferredCompiler)
    _ENTRY = dict(cache=True, pipeline_class=linking.EntryCompiler)
else:
    _COMPILED_ONLY = dict(cache=True)
    _ENTRY = dict(cache=True)


class CompiledOnly(CPUDispatcher):
    """A numba dispatcher built without a CPython entry point: a call from Python would jump through
    the missing entry (a crash), so it raises instead. Compiled callers call it as usual."""

    def __call__(self, *args, **kws):
        raise TypeError(f"{self.py_func.__module__}.{self.py_func.__qualname__} is compiled for compiled callers "
                        "only (jcompile); call it from a numba function, or compile it with jcompile_entry")

    def get_call_template(self, args, kws):
        """One compiled signature per argument types: a constant argument (a literal True, 0) is typed as
        its plain type, not compiled as a copy per value."""
        return super().get_call_template(tuple(types.unliteral(a) for a in args),
                                         {k: types.unliteral(v) for k, v in kws.items()})


class CompileOnce(CPUDispatcher):
    """A Python entry (`jcompile_entry`) whose compile, or load from the cache, at a call from Python
    holds the cache's file lock (`cachekey.compile_lock`): processes starting at once with an empty cache
    compile it once; the others wait, then load what the first saved. A call of a compiled signature takes
    no lock."""

    def _compile_for_args(self, *args, **kws):
        with compile_lock():
            return super()._compile_for_args(*args, **kws)


def jcompile(fn):
    """The kernel's compiler: ``numba.njit``, for compiled callers only (no CPython or C entry point
    is built; a call from Python raises TypeError): lowered to LLVM IR, which its callers link
    (`linking.DeferredCompiler`; nothing of its own to cache)."""
    with kernel_cache(fn):
        d = njit(no_cpython_wrapper=True, no_cfunc_wrapper=True, _nrt=True, **_COMPILED_ONLY)(fn)
    d.__class__ = CompiledOnly  # the same dispatcher, with the guarded Python call
    return d


def jcompile_entry(fn):
    """`jcompile` with a Python entry point: for `newmark.kernel` (the compiled `run` and `initialise`)
    and the Python entries of `newmark` for the tests and benchmarks (force laws, geometric force and
    tangent, `newmark.new_work`); compiled at their first call from Python."""
    with kernel_cache(fn):
        d = njit(_nrt=True, **_ENTRY)(fn)
    d.__class__ = CompileOnce  # the same dispatcher, compiled once for the processes sharing its cache
    return d


def jinline(fn):
    """`jcompile` for the small phases that take the contract's groups (``ops``, ``st``, ``w``):
    inlined into their caller at compile time (``inline="always"``), because a call passes each
    group by value (every array of it), which would cost more than the phase itself."""
    with kernel_cache(fn):
        return njit(cache=True, inline="always")(fn)


def jcall(fn):
    """`jcompile` for a phase that takes the contract's groups and allocates no array: compiled once
    and called (not inlined), without numba's reference counting (``_nrt=False``). A call of a
    reference-counted function passes every array of the groups with an atomic increment and
    decrement each (about 0.7 us a call for ``ops``, ``st``, ``w``); without them, about 0.15 us.
    An allocation inside such a function is a compile error; the reference-counted functions it
    calls (`jcompile`) manage their own arrays, and must not return one."""
    with kernel_cache(fn):
        d = njit(no_cpython_wrapper=True, no_cfunc_wrapper=True, _nrt=False, **_COMPILED_ONLY)(fn)
    d.__class__ = CompiledOnly
    return d


# force laws
hunt_crossley = jcompile_entry(laws.hunt_crossley)
wall_potential = jcompile_entry(laws.wall_potential)
wall_divided_difference = jcompile_entry(laws.wall_divided_difference)
friction_torque = jcompile_entry(laws.friction_torque)
bit_force = jcompile_entry(laws.bit_force)
bit_torque = jcompile_entry(laws.bit_torque)
bit_regularisation = jcompile_entry(laws.bit_regularisation)
free_flight_crossing = jcompile_entry(laws.free_flight_crossing)

# the constant load of the parameters c, V0, Omega
lifted_load = jcompile(operators.lifted_load)

# step control
step_size = jcompile(control.step_size)
newton_stop = jcompile(control.newton_stop)
newton_damping = jcompile(control.newton_damping)
reject_unconverged = jcompile(control.reject_unconverged)
contact_events = jcompile(control.contact_events)
reject_for_contact = jcompile(control.reject_for_contact)
lookahead_applies = jcompile(control.lookahead_applies)
onset_ahead = jcompile(control.onset_ahead)
tally_lookahead = jcompile(control.tally_lookahead)
grow_step = jcompile(control.grow_step)
close_balance = jcompile(control.close_balance)
record_extremes = jcompile(control.record_extremes)
