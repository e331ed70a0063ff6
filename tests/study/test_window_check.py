"""`uqdrill window STUDY.py` end to end on a tiny drillstring (8 elements, 1.2 s, in this process), its
bad input refused before any work, and the window warning of the report: from the study's own check,
a stale check refused, and studies/quick.py's report warned from the packaged reference."""

from __future__ import annotations

import json
import textwrap

import pytest
import xarray as xr
from study_helpers import REPO, write_study

from uqdrill.cli import main
from uqdrill.study import load_study

TINY = textwrap.dedent("""
    import chaospy
    from uqdrill.study import Study

    study = Study(name="tiny", random={"mu_fs": chaospy.Uniform(2.5e-4, 7.5e-4)}, n_samples=2, seed=3,
                  qois=["rop", "mean_weight_on_bit", "shock_rate"],
                  simulation={"n_elements": 8, "t_end": 0.6, "transient": 0.2})
""")
ARGS = ["--t-end", "1.2", "--twins", "2", "--samples", "1", "--scheduler", "synchronous"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The tiny study's store (2 realisations) and its window check next to it."""
    from uqdrill.study import run

    d = tmp_path_factory.mktemp("window")
    f = write_study(d, TINY, "tiny.py")
    store = d / "tiny.zarr"
    run(load_study(str(f)), store=store, scheduler="synchronous", progress=False)
    rc = main(["window", str(f), *ARGS, "--store", str(store), "--qoi", "rop", "mean_weight_on_bit", "shock_rate",
               "axial_efficiency", "bit_speed_cov", "mean_impact_speed"])
    assert rc == 0
    return f, store


def test_window_command_writes_the_check_next_to_the_store(tiny, capsys):
    f, store = tiny
    js = store.with_name("tiny.window.json")
    assert js.is_file() and js.with_suffix(".csv").is_file() and js.with_suffix(".png").stat().st_size > 5000
    doc = json.loads(js.read_text())
    names = [r["quantity"] for r in doc["quantities"]]
    assert names == ["rop", "mean_weight_on_bit", "shock_rate", "axial_efficiency", "bit_speed_cov", "mean_impact_speed"]
    s = doc["settings"]
    assert s["windows"][0] == [0.2, 0.6] and s["t_end"] == 1.2 and s["twins"] == 2 and len(doc["points"]) == 2
    assert doc["points"][0]["label"] == "median" and doc["points"][0]["values"]["mu_fs"] == pytest.approx(5e-4)
    # the twins differ by the replicates' perturbation, by at most 1e-9 relative
    for p in doc["points"]:
        m = p["values"]["mu_fs"]
        assert len(set(p["mu_fs_twins"])) == 2 and all(abs(t / m - 1) <= 1e-9 for t in p["mu_fs_twins"])
    for r in doc["quantities"]:
        assert 0.0 <= r["spin_up"] <= 0.6 and r["long_window"][1] == pytest.approx(1.2)
        assert r["required_window"] > 0 and len(r["windows"][0]["rel_bias_by_point"]) == 2
        # 1.2 s of 8 elements: the twins have not separated, so their spread is not taken as the noise
        assert r["twins_separated"] == [False, False] and r["noise"] == "within"
        assert r["windows"][0]["se_from"] == "within" and r["windows"][0]["rel_se"] > 0
    # the check's rop on its long window is the simulation's rop of that window (the twins of 1.2 s at
    # 8 elements have not separated yet): the check's series are the model's
    from uqdrill.physics.params import Parameters
    from uqdrill.physics.simulation import run_simulation

    rop = doc["quantities"][0]
    mu = doc["points"][0]["mu_fs_twins"][0]
    q = run_simulation(Parameters.preset("enoc2014", mu_fs=mu), t_end=1.2, n_elements=8,
                       transient=rop["long_window"][0], progress=False).qoi
    assert rop["long_mean_by_point"][0] == pytest.approx(q["rop"], rel=1e-4)


@pytest.mark.parametrize("args, pattern", [
    (["--qoi", "stick_slip_severity"], r"--qoi stick_slip_severity: not covered by the window check; allowed: rop"),
    (["--t-end", "0.5"], r"--t-end 0.5: must be longer than the study's window \[0.2, 0.6\] s"),
    (["--twins", "0"], r"--twins 0: must be an integer >= 1"),
    (["--window", "1,3"], r"--window 1,3: must satisfy 0 <= start < end <= --t-end"),
])
def test_bad_input_is_refused_before_any_work(tmp_path, capsys, monkeypatch, args, pattern):
    import re

    import uqdrill.study.cluster as cl

    f = write_study(tmp_path, TINY, "tiny.py")
    monkeypatch.setattr(cl, "connect", lambda *a, **k: pytest.fail("work started"))
    base = ["--t-end", "1.2", "--scheduler", "synchronous"]
    rc = main(["window", str(f), *base, *args, "--out", str(tmp_path / "x.json")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and re.search(pattern, err), err
    assert not (tmp_path / "x.json").exists()


def test_pilot_points_median_samples_and_corners():
    from uqdrill.study.window import pilot_points

    quick = load_study(str(REPO / "studies" / "quick.py"))
    pts = pilot_points(quick, samples=1, corners=True)
    assert [p["label"] for p in pts] == ["median", "sample 1", "corner --", "corner -+", "corner +-", "corner ++"]
    assert pts[0]["values"]["mu_fs"] == pytest.approx(5e-4) and 170 < pts[0]["values"]["alpha_br"] < 190
    # mu_fs has a bounded support: its corners are its bounds; alpha_br's Gamma has an unbounded tail (and
    # the lower bound 0): its 1 % / 99 % quantiles
    assert [pts[i]["values"]["mu_fs"] for i in (2, 4, 5)] == pytest.approx([2.5e-4, 2.5e-4, 7.5e-4])
    assert 130 < pts[2]["values"]["alpha_br"] < 150 < 220 < pts[4]["values"]["alpha_br"] < 230
    assert pilot_points(quick, samples=1)[1] == pts[1]  # the samples come from their own stream
    sens = load_study(str(REPO / "studies" / "sensitivity.py"))
    with pytest.raises(ValueError, match="--corners: the study has 7 random inputs"):
        pilot_points(sens, corners=True)


def test_report_carries_the_warning_of_its_own_check_and_refuses_a_stale_one(tiny, tmp_path, capsys):
    from uqdrill.report import build_report

    f, store = tiny
    res = build_report(store, tmp_path / "r1", bootstrap=False)
    w = res["summary"]["window"]
    check = json.loads(store.with_name("tiny.window.json").read_text())
    failing = [r["quantity"] for r in check["quantities"] if r["windows"][0]["fails"]]
    assert w["source"] == str(store.with_name("tiny.window.json")) and w["failures"] == failing
    assert main(["report", str(store), "--out", str(tmp_path / "r0"), "--no-bootstrap"]) == 0
    printed = capsys.readouterr().out
    assert w["line"] in printed and all(f"warning: {x}" in printed for x in w["warnings"])
    html = res["html"].read_text()
    assert w["line"].split(";")[0] in html and "window check: " in html
    for q, line in zip(failing, w["warnings"]):
        assert line.startswith(f"window [0.2, 0.6] s is biased by") and f"% for {q} against [" in line
        assert line.replace("'", "&#x27;") in html
    # summary.csv carries the verdict per quantity: the bias of the check, its interval, the tolerance
    import pandas as pd

    csv = pd.read_csv(res["csv"]).set_index("quantity")
    judged = [r for r in check["quantities"] if r["quantity"] in csv.index]
    assert judged
    for r in judged:
        row, wv = csv.loc[r["quantity"]], r["windows"][0]
        assert bool(row["window_checked"]) and bool(row["window_fails"]) == bool(wv["fails"])
        assert (row["window_start"], row["window_end"]) == pytest.approx((0.2, 0.6))
        assert row["window_rel_bias"] == pytest.approx(wv["rel_bias"], rel=1e-12)
        assert row["window_rel_bias_low"] <= row["window_rel_bias"] <= row["window_rel_bias_high"]
        assert row["window_tolerance"] == pytest.approx(wv["tolerance"])
    unjudged = [q for q in csv.index if q not in {r["quantity"] for r in check["quantities"]}]
    assert all(not bool(csv.loc[q, "window_checked"]) for q in unjudged)
    # the same check for another mesh is stale: refused, named, and the window is not judged
    js = store.with_name("tiny.window.json")
    saved = js.read_text()
    try:
        doc = json.loads(saved)
        doc["settings"]["match"]["simulation"]["n_elements"] = 9
        js.write_text(json.dumps(doc))
        w2 = build_report(store, tmp_path / "r2", bootstrap=False)["summary"]["window"]
    finally:
        js.write_text(saved)
    assert w2["source"] is None and not w2["warnings"]
    assert any("is stale" in n and "simulation.n_elements" in n for n in w2["notes"])
    assert "is not checked: run uqdrill window" in w2["line"]


def test_quick_study_is_warned_from_the_packaged_reference():
    from uqdrill.report.window import load_reference, window_summary

    ref = load_reference()
    assert ref is not None and ref["settings"]["windows"][0] == [0.5, 2.0]
    study = load_study(str(REPO / "studies" / "quick.py"))
    ds = xr.Dataset(attrs={"uqdrill_study": json.dumps(study.to_dict())})
    w = window_summary(ds)
    assert w["source"] == "packaged reference"
    expect = [r["quantity"] for r in ref["quantities"] if r["windows"][0]["fails"]]
    assert w["failures"] == expect and len(w["warnings"]) == len(expect)
    assert all(x.startswith("window [0.5, 2] s is biased by") and "packaged reference check" in x for x in w["warnings"])
    assert "reference mesh" not in w["line"]  # quick's own mesh
    # the sensitivity study on its former window [1.5, 3] s, other inputs: judged, with the caveats
    sens = load_study(str(REPO / "studies" / "sensitivity.py"))
    old = sens.replace(simulation={**sens.simulation, "n_elements": 40, "t_end": 3.0, "transient": 1.5})
    w = window_summary(xr.Dataset(attrs={"uqdrill_study": json.dumps(old.to_dict())}))
    assert w["source"] == "packaged reference" and w["window"] == [1.5, 3.0]
    assert "not this study's" in w["line"]
    # as shipped, on the settled window, the short reference does not judge it (its own check does)
    w = window_summary(xr.Dataset(attrs={"uqdrill_study": json.dumps(sens.to_dict())}))
    assert w["source"] is None and w["window"] == [13.45, 33.85]
    # a window the reference did not judge is not guessed
    other = study.replace(simulation={**study.simulation, "transient": 0.7})
    w = window_summary(xr.Dataset(attrs={"uqdrill_study": json.dumps(other.to_dict())}))
    assert w["source"] is None and "not among its windows" in " ".join(w["notes"])


@pytest.mark.slow
def test_the_quick_study_report_carries_the_warning_without_a_check(tmp_path):
    """studies/quick.py as shipped (2 of its realisations, in this process): its report states the bias of
    its window [0.5, 2] s from the packaged reference, on the first screen of the page."""
    from uqdrill.report import build_report
    from uqdrill.report.window import load_reference
    from uqdrill.study import run

    quick = load_study(str(REPO / "studies" / "quick.py")).replace(n_samples=2)
    store = tmp_path / "quick.zarr"
    run(quick, store=store, scheduler="synchronous", progress=False)
    res = build_report(store, tmp_path / "rep", ["rop", "mean_weight_on_bit"], bootstrap=False)  # two: fewer figures
    w = res["summary"]["window"]
    ref = load_reference()
    rop = next(r for r in ref["quantities"] if r["quantity"] == "rop")["windows"][0]
    assert w["source"] == "packaged reference" and "rop" in w["failures"] and rop["rel_bias"] < -0.1
    html = res["html"].read_text()
    answer = html[html.index('<section id="answer">'):html.index('<section id="verdicts">')]
    assert f"window [0.5, 2] s is biased by {100 * rop['rel_bias']:+.2g} % for rop against [" in answer
    assert "packaged reference check (benchmarks/window_reference.py" in answer


TINY_MF = textwrap.dedent("""
    import chaospy
    from uqdrill.study import MultifidelityStudy, Study

    high = Study(name="tinymf", random={"mu_fs": chaospy.Uniform(2.5e-4, 7.5e-4)}, n_samples=1, seed=3, rule="random",
                 qois=["rop", "mean_weight_on_bit"], simulation={"n_elements": 8, "t_end": 0.6, "transient": 0.2})
    study = MultifidelityStudy(high, fidelities={"short": {"stop": 0.4}}, quantities=["mean_weight_on_bit"], pilot=4,
                               budget=10.0)
""")


def test_window_of_a_multifidelity_study_is_its_high_fidelity_window_with_the_nested_ones(tmp_path, monkeypatch, capsys):
    """A MultifidelityStudy: the check of its high-fidelity study, its nested window judged beside the
    study's own, written next to the high-fidelity store of its folder."""
    f = write_study(tmp_path, TINY_MF, "tinymf.py")
    monkeypatch.chdir(tmp_path)
    assert main(["window", str(f), "--t-end", "0.9", "--twins", "2", "--samples", "0", "--scheduler", "synchronous",
                 "--qoi", "mean_weight_on_bit", "--no-figure"]) == 0
    doc = json.loads((tmp_path / "results" / "tinymf.mf" / "high.window.json").read_text())
    assert doc["settings"]["windows"] == [[0.2, 0.6], [0.2, 0.4]]
    assert [r["quantity"] for r in doc["quantities"]] == ["mean_weight_on_bit"]
    assert len(doc["quantities"][0]["windows"]) == 2
    assert "bias of [0.2, 0.4] s: mean_weight_on_bit " in capsys.readouterr().out  # the nested window printed


def test_the_long_run_defaults_past_a_long_study_window():
    """Without --t-end the long run is 30 s, or 1.5 x the study's t_end for a study whose window ends later
    (a settled-window study, [13.45, 33.85] s, is judged against 51 s runs instead of being refused)."""
    from uqdrill.study.window import default_t_end

    assert default_t_end(0.6) == 30.0 and default_t_end(20.0) == 30.0 and default_t_end(33.85) == 51.0
