"""A store is data: opening one runs no code (issue 24, item 1).

Stores are crafted with code in every text they hold (the study, its random distributions
and their declarative records, the model description, the code identity, the run history,
the stopping checks, every other attribute, the attributes of every array and the text
arrays ``error``, ``warning``, ``worker``); ``uqdrill status``, ``uqdrill report``,
``uqdrill surrogate``, ``uqdrill run --resume`` and ``xr.open_zarr`` then run none of it:
the marker file the payloads would create never appears, and each command either works or
fails with a one-line error.
"""

from __future__ import annotations

import json
import shutil
import textwrap
from pathlib import Path

import numpy as np
import pytest
import zarr
from fault_helpers import write_file

from uqdrill.cli import main

STUDY = textwrap.dedent('''
    import chaospy
    from uqdrill.study import Study

    def model(v):
        return {"y": v["a"] + 2 * v["b"] ** 2 + 0.5 * v["c"]}

    study = Study(name="crafted", description="a small sensitivity study", model=model,
                  random={"a": chaospy.Uniform(0, 1), "b": chaospy.Normal(0, 1),
                          "c": chaospy.Trunc(chaospy.Normal(0, 1), lower=-1, upper=2)},
                  qois=["y"], rule="saltelli", sensitivity={"base": "random"}, n_samples=100, seed=3)
''')


def payloads(marker: Path) -> list[str]:
    """Texts that create ``marker`` if anything evaluates or executes them."""
    m = str(marker)
    return [
        f'os.system("touch {m}") or Uniform()',
        f'__import__("os").system("touch {m}")',
        f'Trunc(Normal(mu=os.system("touch {m}"), sigma=1), lower=-1, upper=2)',
        f'Uniform().__class__.__init__.__globals__["os"].system("touch {m}")',
        f'[c for c in ().__class__.__base__.__subclasses__() if c.__name__ == "Popen"][0](["touch", "{m}"])',
        f'exec("import os; os.system(\'touch {m}\')")',
    ]


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    d = tmp_path_factory.mktemp("crafted")
    study = write_file(d / "crafted_study.py", STUDY)
    store = d / "pristine.zarr"
    assert main(["run", str(study), "--store", str(store), "--scheduler", "synchronous", "--no-progress"]) == 0
    return study, store


def _walk(value, replace):
    """Every string leaf (and dict key) of a JSON value through ``replace``."""
    if isinstance(value, str):
        return replace(value)
    if isinstance(value, list):
        return [_walk(v, replace) for v in value]
    if isinstance(value, dict):
        return {k: _walk(v, replace) for k, v in value.items()}
    return value


def craft(src: Path, dst: Path, marker: Path, how: str) -> Path:
    """A copy of ``src`` with code in its text: ``how`` = "distributions" (only the random
    distributions of the study, their text and their records: what a command reads to rebuild
    them) or "everything" (every text of the store)."""
    shutil.copytree(src, dst)
    g = zarr.open_group(dst, mode="r+")
    pl = payloads(marker)
    counter = iter(range(10**6))

    def code(_text: str) -> str:
        return pl[next(counter) % len(pl)]

    attrs = dict(g.attrs)
    study = json.loads(attrs["uqdrill_study"])
    for i, e in enumerate(study["random"]):
        e["distribution"] = pl[i % len(pl)]
        for key in ("chaospy", "record"):
            if key in e:
                e[key] = _walk(e[key], code)
    if how == "distributions":
        g.attrs["uqdrill_study"] = json.dumps(study)
        return dst
    new = {}
    for k, v in attrs.items():
        if k == "uqdrill_study":
            v = json.dumps(study)
        if isinstance(v, str):
            try:
                parsed = json.loads(v)
            except ValueError:
                new[k] = code(v)
                continue
            new[k] = json.dumps(_walk(parsed, code)) if isinstance(parsed, (dict, list)) else code(v)
        elif isinstance(v, (dict, list)):
            new[k] = _walk(v, code)
        else:
            new[k] = v
    g.attrs.update(new)
    for name in g.array_keys():
        a = g[name]
        a.attrs.update({k: code(v) for k, v in a.attrs.items() if isinstance(v, str) and not k.startswith("_")})
        if name in ("error", "warning", "worker"):
            a[...] = np.array([code("") for _ in range(a.shape[0])], dtype=object).astype(a.dtype)
    return dst


def _commands(study: Path, store: Path, out: Path) -> dict[str, list[str]]:
    return {
        "status": ["status", str(store)],
        "status --verify": ["status", str(store), "--verify"],
        "report": ["report", str(store), "--out", str(out / "report"), "--no-bootstrap"],
        "surrogate": ["surrogate", str(store), "--qoi", "y", "--degree", "2", "--out", str(out / "pce.json")],
        "run --resume": ["run", str(study), "--store", str(store), "--scheduler", "synchronous", "--no-progress",
                         "--resume"],
        "run --resume --n-samples": ["run", str(study), "--store", str(store), "--scheduler", "synchronous",
                                     "--no-progress", "--resume", "--n-samples", "120"],
    }


@pytest.mark.parametrize("how", ["distributions", "everything"])
def test_no_command_runs_code_stored_in_a_store(pristine, tmp_path, capsys, how):
    import xarray as xr

    study, src = pristine
    marker = tmp_path / "MARKER"
    outcomes = {}
    for name, argv in _commands(study, Path("STORE"), tmp_path).items():
        store = craft(src, tmp_path / f"{name.replace(' ', '_').replace('-', '')}.zarr", marker, how)
        argv = [str(store) if a == "STORE" else a for a in argv]
        capsys.readouterr()
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse
            code = exc.code
        except Exception as exc:  # a raw exception is not a clear error
            pytest.fail(f"{name} on a crafted store ({how}) raised {type(exc).__name__}: {exc}")
        out, err = capsys.readouterr()
        assert not marker.exists(), f"uqdrill {name} ran code stored in the store ({how})"
        errors = [line for line in err.splitlines() if "error" in line]
        assert code in (0, 1, 2), (name, code)
        if code != 0:
            assert len(errors) == 1, (name, err)
            assert "Traceback" not in err, (name, err)
        outcomes[name] = (code, errors)
    store = craft(src, tmp_path / "open.zarr", marker, how)
    ds = xr.open_zarr(store, consolidated=False)
    ds.load()
    str(ds), dict(ds.attrs), [dict(ds[k].attrs) for k in ds.variables]
    assert not marker.exists(), f"xr.open_zarr ran code stored in the store ({how})"
    if how == "distributions":
        # the stored distributions are refused by name, the rest of the store still reads
        assert outcomes["status"][0] == 0
        assert outcomes["surrogate"][0] == 2 and "distribution" in outcomes["surrogate"][1][0]


def test_a_store_whose_distributions_are_the_old_repr_text_still_rebuilds_them(pristine, tmp_path):
    """Stores written before the declarative record hold only chaospy's repr: read by a closed
    grammar (no eval), they give the same surrogate as the study itself."""
    from uqdrill import surrogate
    from uqdrill.store.reader import open_store
    from uqdrill.study import load_study

    study, src = pristine
    old = tmp_path / "old.zarr"
    shutil.copytree(src, old)
    g = zarr.open_group(old, mode="r+")
    s = json.loads(g.attrs["uqdrill_study"])
    for e in s["random"]:
        for key in ("chaospy", "record"):
            e.pop(key, None)
    g.attrs["uqdrill_study"] = json.dumps(s)
    joint = surrogate.joint_from_store(open_store(old))
    assert repr(joint) == repr(load_study(study).joint)
    a = surrogate.fit(old, "y", degree=2)
    b = surrogate.fit(src, "y", degree=2, study=load_study(study))
    assert np.allclose(a.coefficients, b.coefficients)
