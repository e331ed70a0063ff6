"""The kernel stays readable (issue 20): small modules, short compiled functions, few parameters."""

from __future__ import annotations

import ast
from pathlib import Path

import uqdrill.physics.integrate as integrate_pkg

ROOT = Path(integrate_pkg.__file__).resolve().parent


def _modules():
    return sorted(p for p in ROOT.rglob("*.py") if "__pycache__" not in p.parts)


def _kernel_functions():
    for path in _modules():
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef) and any(
                    any(k in ast.unparse(d) for k in ("jcompile", "jcall", "jinline", "njit")) for d in node.decorator_list):
                yield path.relative_to(ROOT).as_posix(), node


def test_no_module_of_integrate_is_over_450_lines():
    long = {p.relative_to(ROOT).as_posix(): n for p in _modules() if (n := len(p.read_text().splitlines())) > 450}
    assert not long, long


def test_no_kernel_function_is_over_80_lines_or_10_parameters_and_run_is_under_100():
    functions = list(_kernel_functions())
    assert len(functions) > 20  # the phases are compiled functions
    too_long = [(f, n.name) for f, n in functions if n.end_lineno - n.lineno + 1 > 80]
    too_many = [(f, n.name) for f, n in functions if len(n.args.args) > 10]
    assert not too_long and not too_many, (too_long, too_many)
    run = next(n for f, n in functions if f == "newmark.py" and n.name == "_run")  # the body of run
    assert run.end_lineno - run.lineno + 1 < 100


def test_the_step_control_is_plain_python_compiled_by_name():
    """integrate/control.py (like forces/laws.py) imports no numba: the twin calls it uncompiled."""
    from uqdrill.physics.integrate import control, reference
    from uqdrill.physics.integrate.phases import jit

    assert "import numba" not in (src_control := (ROOT / "control.py").read_text()) and "from numba" not in src_control
    names = [n for n in dir(control) if callable(getattr(control, n)) and getattr(getattr(control, n), "__module__", "")
             == control.__name__]
    assert set(names) <= set(dir(jit)), "every step-control function is compiled for the kernel"
    for n in names:
        assert getattr(jit, n).py_func is getattr(control, n)
    src = (ROOT / "reference.py").read_text()
    assert all(f"control.{n}(" in src for n in names), "the twin calls every step-control function"
    assert reference.control is control
