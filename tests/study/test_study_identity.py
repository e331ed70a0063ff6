"""A study's hash is a function of its declaration only (uqdrill.study.identity).

Nothing here pins a hash value (those may differ between versions of chaospy's reprs): the same
declaration must give the same hash in another process, another working directory and another
string-hash seed, whatever was computed before, and every way the hash reaches a store agrees.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import chaospy
import study_models as m
from study_helpers import REPO

from uqdrill.study import Study, identity, load_study

SHIPPED = ["quick", "sensitivity", "robust_rop", "model_uncertainty"]


def _declared(**kw):
    return Study(**{"name": "h", "model": m.quadratic, "random": {"a": chaospy.Normal(1, 0.1), "b": chaospy.Uniform(0, 1)},
                    "qois": ["y"], **kw})


def test_the_same_declaration_twice_has_the_same_hash_whatever_was_asked_between():
    for kw in ({}, {"rule": "sobol", "n_samples": 16}, {"sensitivity": True, "rule": "sobol", "n_samples": 8},
               {"replicates": 2, "n_samples": 4}):
        a = _declared(**kw)
        h = a.hash
        a.validate()
        a.store_layout()
        a.to_dict()
        assert a.hash == h == _declared(**kw).hash == identity.study_hash(a)
        assert a.store_layout().study_hash == h
        assert json.loads(a.to_json())["rule"] == a.rule


def test_a_shipped_study_has_the_same_hash_in_another_process_directory_and_hash_seed(tmp_path):
    here = {name: load_study(REPO / "studies" / f"{name}.py").hash for name in SHIPPED}
    code = ("import json, sys\nfrom uqdrill.study import load_study\n"
            "print(json.dumps({n: load_study(sys.argv[1] + '/studies/' + n + '.py').hash for n in sys.argv[2:]}))")
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    out = subprocess.run([sys.executable, "-c", code, str(REPO), *reversed(SHIPPED)], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == here
