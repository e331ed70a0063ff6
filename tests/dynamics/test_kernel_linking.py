"""Functions for compiled callers only are linked into their entry as LLVM IR (phases/linking.py)."""

from __future__ import annotations

import numpy as np
from numba import njit

import pytest

from uqdrill.physics.integrate.phases import cachekey

if not cachekey.LINKING:
    pytest.skip("the kernel uses numba's own pipelines here (cachekey.LINKING is off)", allow_module_level=True)

from uqdrill.physics.integrate.phases import linking  # noqa: E402

DEFERRED = dict(no_cpython_wrapper=True, no_cfunc_wrapper=True, pipeline_class=linking.DeferredCompiler)


@njit(**DEFERRED)
def _leaf(a):
    return np.max(a) if a.size else 0.0  # a numba overload: a finalised library of numba's


@njit(**DEFERRED)
def _middle(a):
    return _leaf(a) + _leaf(a[:1])


@njit(**DEFERRED)
def _other(a):
    return 2.0 * _leaf(a)


@njit(pipeline_class=linking.EntryCompiler)
def _entry(a):
    return _middle(a) + _other(a)


def test_an_entry_links_each_deferred_function_once_callers_before_callees():
    a = np.arange(5.0)
    assert _entry(a) == 4.0 + 0.0 + 8.0
    lib = _entry.overloads[_entry.signatures[0]].library
    deferred = {d.py_func.__name__: d.overloads[d.signatures[0]].library for d in (_leaf, _middle, _other)}
    for d in deferred.values():
        assert isinstance(d, linking.DeferredLibrary) and not d._finalized  # no machine code of its own
    order = lib._linking_libraries
    assert len(order) == len(set(order))
    pos = {name: order.index(d) for name, d in deferred.items()}
    assert pos["_middle"] < pos["_leaf"] and pos["_other"] < pos["_leaf"]
    assert not [f.name for f in lib._final_module.functions if f.is_declaration and f.name.startswith("_ZN")]
