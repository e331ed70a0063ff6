"""A new sampling rule is two files: its declaration (``store/rules.py``) and its uniforms
(``study/sampling.py``). The test adds one to a copy of the package, edits nothing else, and runs
a study of the new rule end to end in a separate process: sampling, store, extension, intervals,
report (docs/architecture.md, "Every place a new sampling rule touches")."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import uqdrill

NOTE = "Twin of the iid rule, declared by the test of the two-file recipe (n_resamples {n_resamples})."
METHOD = "Student t interval of the test rule"


def _insert_after(path: Path, anchor: str, text: str) -> None:
    src = path.read_text()
    assert src.count(anchor) == 1, f"{path.name}: the anchor {anchor!r} is not there once"
    path.write_text(src.replace(anchor, anchor + text))


def _add_rule(pkg: Path) -> set[str]:
    """The recipe: a member of Rule and its RuleInfo; a Design for its uniforms. Returns the files edited."""
    rules = pkg / "store" / "rules.py"
    _insert_after(rules, '    SALTELLI = "saltelli"\n', '    IID_TWIN = "iid_twin"\n')
    _insert_after(rules, "RULE_INFO: dict[Rule, RuleInfo] = {\n", textwrap.indent(textwrap.dedent(f"""\
        Rule.IID_TWIN: RuleInfo(
            Rule.IID_TWIN, continues=True, in_rounds=False, intervals=IntervalFamily.IID,
            mean_method={METHOD!r}, note={NOTE!r}),
        """), "    "))
    sampling = pkg / "study" / "sampling.py"
    src = sampling.read_text()
    lines = [ln for ln in src.splitlines(keepends=True) if ln.startswith("    Rule.RANDOM: Design(")]
    assert len(lines) == 1, "the DESIGNS entry of the random rule is not one line"
    _insert_after(sampling, lines[0], lines[0].replace("Rule.RANDOM", "Rule.IID_TWIN"))
    return {"store/rules.py", "study/sampling.py"}


SCRIPT = textwrap.dedent("""
    import json, sys
    import chaospy
    import numpy as np
    import uqdrill
    from uqdrill.report import build_report
    from uqdrill.study import Study, run

    out, METHOD = sys.argv[1], sys.argv[3]
    assert uqdrill.__file__.startswith(sys.argv[2]), uqdrill.__file__

    def study(rule, n):
        return Study(name="two_files", model=lambda v: {"y": 2.0 * v["a"] + v["b"] ** 2},
                     random={"a": chaospy.Uniform(0, 1), "b": chaospy.Normal(0, 1)}, qois=["y"],
                     n_samples=n, seed=7, rule=rule)

    first = run(study("iid_twin", 40), store=f"{out}/twin.zarr", scheduler="synchronous", progress=False).a.values
    grown = run(study("iid_twin", 64), store=f"{out}/twin.zarr", scheduler="synchronous", progress=False,
                resume=True)
    plain = run(study("random", 64), store=f"{out}/plain.zarr", scheduler="synchronous", progress=False)
    rep = build_report(f"{out}/twin.zarr", f"{out}/report", bootstrap=False)
    html = open(f"{out}/report/report.html").read()
    json.dump({"rule": grown.attrs["sampling_rule"], "n": int(grown.status.size),
               "first_rows_kept": bool(first.size == 40 and np.array_equal(grown.a.values[:40], first)),
               "same_points_as_random": bool(np.array_equal(grown.a.values, plain.a.values)
                                             and np.array_equal(grown.b.values, plain.b.values)),
               "ok": int((grown.status.values == 1).sum()),
               "note": rep["summary"]["sampling"]["note"], "note_in_html": rep["summary"]["sampling"]["note"] in html,
               "method_in_summary": METHOD in json.dumps(rep["summary"], default=str),
               "method_in_html": METHOD in html},
              open(f"{out}/result.json", "w"))
""")


def test_a_rule_added_in_two_files_runs_grows_and_is_reported(tmp_path):
    pkg = tmp_path / "copy" / "uqdrill"
    shutil.copytree(Path(uqdrill.__file__).parent, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    before = {p.relative_to(pkg).as_posix(): p.read_bytes() for p in pkg.rglob("*.py")}
    edited = _add_rule(pkg)
    after = {p.relative_to(pkg).as_posix(): p.read_bytes() for p in pkg.rglob("*.py")}
    assert {k for k in after if after[k] != before.get(k)} == edited
    script = tmp_path / "run_rule.py"
    script.write_text(SCRIPT)
    out = tmp_path / "out"
    out.mkdir()
    env = {**os.environ, "PYTHONPATH": str(pkg.parent), "MPLBACKEND": "Agg"}
    r = subprocess.run([sys.executable, str(script), str(out), str(pkg), METHOD], capture_output=True, text=True,
                       timeout=300, env=env, cwd=str(tmp_path))
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads((out / "result.json").read_text())
    assert res["rule"] == "iid_twin" and res["n"] == 64 and res["ok"] == 64
    assert res["first_rows_kept"]  # the extension continued the sequence of the first 40 rows
    assert res["same_points_as_random"]  # the uniforms of the random rule, as declared
    assert res["note"] == NOTE.format(n_resamples=999) and res["note_in_html"]
    assert res["method_in_summary"] and res["method_in_html"]  # the interval of the mean: the declared method
