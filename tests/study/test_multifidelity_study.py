"""Multifidelity studies (uqdrill.study.multifidelity): common random numbers across the models' stores,
the pilot -> allocation -> estimation sequence, kill + resume bit for bit, the nested window of the
drillstring (bit for bit the prefix of the full run), and the errors before any work."""

from __future__ import annotations

import json

import chaospy
import numpy as np
import pytest
import xarray as xr

import study_models as sm
from uqdrill.study import MultifidelityStudy, Study, run_multifidelity
from uqdrill.study import multifidelity as mfmod
from uqdrill.study import runner

PI = np.pi
RANDOM = {k: chaospy.Uniform(-PI, PI) for k in ("a", "b", "c")}
#: the Ishigami mean: 7 / 2 (the noise has mean 0)
TRUE_MEAN = 3.5


def _study(**kw):
    base = Study(name="ish", model=sm.ishigami_high, random=RANDOM, qois=["y", "noise"], n_samples=1, seed=11)
    args = dict(fidelities={"cheap": {"model": sm.ishigami_low}}, quantities=["y", "noise"], pilot=20,
                budget=150.0, costs={"high": 1.0, "cheap": 0.02})
    args.update(kw)
    return MultifidelityStudy(base, **args)


def _open(path):
    return xr.open_zarr(path, consolidated=False, chunks=None)


def test_models_share_inputs_and_streams_and_the_estimate_is_unbiased(tmp_path):
    mf = _study()
    res = run_multifidelity(mf, tmp_path / "mf", scheduler="synchronous")
    rec = res["allocation"]
    a = rec["allocations"][rec["chosen"]]
    assert not a["fell_back"] and a["variance_reduction"] > 2.0  # rho ~0.95 at a 50x cost ratio
    hi, lo = _open(tmp_path / "mf" / "high.zarr"), _open(tmp_path / "mf" / "cheap.zarr")
    n = hi.sizes["realization"]
    assert n == 20 + a["samples"][0] and lo.sizes["realization"] == 20 + a["samples"][1] > n
    for k in ("a", "b", "c", "noise"):  # common random numbers: the inputs and the stream of sample i
        np.testing.assert_array_equal(hi[k].values[:n], lo[k].values[:n])
    e = res["estimates"]["y"]
    iv = e["interval"]
    # the estimate against the exact mean: within 3 of its own (realised) standard errors
    assert abs(e["estimate"] - TRUE_MEAN) < 3.0 * np.sqrt(e["realised_variance"])
    assert iv["low"] < e["estimate"] < iv["high"]
    # the realised variance agrees with the pilot's prediction (within a factor, 20 pilot samples)
    assert 0.4 < e["realised_variance"] / e["predicted_variance"] < 2.5
    assert e["mc_cost_same_variance"] > 2.0 * a["total_cost"]
    # the noise draws are the same stream in both models: correlation 1 in the pilot
    assert res["estimates"]["noise"]["rho"][1] == pytest.approx(1.0, abs=1e-12)
    text = (tmp_path / "mf" / "report.md").read_text()
    assert "## Allocation" in text and "| y |" in text
    assert json.loads((tmp_path / "mf" / "estimates.json").read_text())["estimates"]["y"]["estimate"] == e["estimate"]


def test_no_gain_falls_back_to_plain_monte_carlo(tmp_path):
    mf = _study(costs={"high": 1.0, "cheap": 0.99})
    res = run_multifidelity(mf, tmp_path / "mf", scheduler="synchronous")
    a = res["allocation"]["allocations"][res["allocation"]["chosen"]]
    assert a["fell_back"] and a["models"] == [0]
    assert "fell back" in (tmp_path / "mf" / "report.md").read_text()
    e = res["estimates"]["y"]
    assert e["method"] == "mc"
    # plain Monte Carlo weighs nothing with the pilot: its samples join the estimation samples
    y = _open(tmp_path / "mf" / "high.zarr")["y"].values
    assert y.size == 20 + a["samples"][0] and e["samples"] == [y.size] and e["n_high"] == y.size
    assert e["estimate"] == pytest.approx(float(np.mean(y)), rel=1e-12)
    assert e["realised_variance"] == pytest.approx(float(np.var(y, ddof=1)) / y.size, rel=1e-9)
    assert _open(tmp_path / "mf" / "cheap.zarr").sizes["realization"] == 20  # the pilot only


class _Killed(Exception):
    pass


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    d = tmp_path_factory.mktemp("whole")
    return d, run_multifidelity(_study(), d, scheduler="synchronous")


@pytest.mark.parametrize("kill_at", [1, 2, 3])
def test_killed_and_resumed_gives_the_same_results_bit_for_bit(tmp_path, monkeypatch, kill_at, uninterrupted):
    mf = _study()
    whole_dir, whole = uninterrupted
    real_run, calls = runner.run, []

    def dying_run(study, *args, **kwargs):  # the driver dies after `kill_at` store runs (pilot, allocation, ...)
        calls.append(study.name)
        if len(calls) == kill_at:
            real_run(study, *args, **kwargs)
            raise _Killed
        return real_run(study, *args, **kwargs)

    monkeypatch.setattr(runner, "run", dying_run)
    with pytest.raises(_Killed):
        run_multifidelity(mf, tmp_path / "cut", scheduler="synchronous")
    monkeypatch.setattr(runner, "run", real_run)
    again = run_multifidelity(mf, tmp_path / "cut", scheduler="synchronous")
    assert json.dumps(again["estimates"], default=float) == json.dumps(whole["estimates"], default=float)
    for m in ("high", "cheap"):
        a, b = _open(whole_dir / f"{m}.zarr"), _open(tmp_path / "cut" / f"{m}.zarr")
        for k in ("a", "b", "c", "y", "noise"):
            np.testing.assert_array_equal(a[k].values, b[k].values)


def test_first_sample_is_the_later_part_of_the_same_sequence(tmp_path):
    full = Study(name="seq", model=sm.with_rng, random={"a": chaospy.Normal(0, 1)}, qois=["y", "u"], n_samples=12, seed=3)
    tail = full.replace(n_samples=5, first_sample=7)
    assert tail.hash != full.hash
    a = runner.run(full, store=tmp_path / "full.zarr", scheduler="synchronous")
    b = runner.run(tail, store=tmp_path / "tail.zarr", scheduler="synchronous")
    for k in ("a", "y", "u"):
        np.testing.assert_array_equal(a[k].values[7:], b[k].values)
    with pytest.raises(ValueError, match="first_sample = 3 needs rule 'random'"):
        full.replace(rule="latin_hypercube", first_sample=3)
    with pytest.raises(ValueError, match="first_sample = -1 must be an integer >= 0"):
        full.replace(first_sample=-1)


@pytest.mark.parametrize("kw, match", [
    (dict(pilot=2), "pilot = 2 must be an integer >= number of models"),
    (dict(budget=None), "give exactly one of budget"),
    (dict(budget=-1.0), "budget = -1.0 must be a finite number > 0"),
    (dict(quantities=["nope"]), r"quantities \['nope'\] are not kept"),
    (dict(method="acvis"), "method = 'acvis'"),
    (dict(fidelities={"high": {"model": sm.ishigami_low}}), "fidelity name 'high'"),
    (dict(fidelities={"short": {"stop": 1.0}}), "nested windows .* need the drillstring model"),
    (dict(costs={"high": 1.0}), "costs = .* a positive number for each of"),
])
def test_bad_declarations_are_refused_before_any_work(kw, match):
    with pytest.raises(ValueError, match=match):
        _study(**kw)


def test_nested_window_of_the_drillstring_is_the_prefix_of_the_full_run_bit_for_bit(tmp_path):
    """The short-window model's stopped runs and the high-fidelity rows' nested-window quantities agree
    exactly on the same samples, so the pilot can read the window from the long runs for free."""
    base = Study(name="ds", random={"mu_fs": chaospy.Uniform(0.2, 0.4)}, n_samples=1, seed=2,
                 simulation={"n_elements": 8, "t_end": 0.8, "transient": 0.2},
                 qois=["rop", "mean_weight_on_bit", "stick_slip_severity", "n_shocks", "n_node_entries"])
    mf = MultifidelityStudy(base, fidelities={"short": {"stop": 0.5}}, quantities=["mean_weight_on_bit"], pilot=4,
                            budget=1e9)
    hi = runner.run(mf.high_study(4), store=tmp_path / "high.zarr", scheduler="synchronous")
    short = runner.run(mf.fidelity_study("short", 1, 3), store=tmp_path / "short.zarr", scheduler="synchronous")
    for q in base.qois:
        np.testing.assert_array_equal(hi[f"{q}__to_0p5s"].values[1:], short[q].values)
        assert not np.array_equal(hi[q].values, hi[f"{q}__to_0p5s"].values) or q == "n_shocks"
    np.testing.assert_array_equal(hi["mu_fs"].values[1:], short["mu_fs"].values)


def test_lumped_fidelity_runs_on_the_same_inputs_with_the_high_fidelity_window(tmp_path):
    base = Study(name="dsl", random={"alpha_br": chaospy.Uniform(160, 200)}, n_samples=1, seed=4,
                 simulation={"n_elements": 8, "t_end": 0.8, "transient": 0.2}, qois=["mean_weight_on_bit", "rop"])
    mf = MultifidelityStudy(base, fidelities={"lumped": {"model": "lumped"}}, quantities=["mean_weight_on_bit"],
                            pilot=4, budget=1e9)
    s = mf.fidelity_study("lumped", 0, 3)
    assert s.simulation == {"t_end": 0.8, "transient": 0.2, "model": "lumped"} and s.qois == ("mean_weight_on_bit",)
    hi = runner.run(mf.high_study(3), store=tmp_path / "high.zarr", scheduler="synchronous")
    lo = runner.run(s, store=tmp_path / "lumped.zarr", scheduler="synchronous")
    np.testing.assert_array_equal(hi["alpha_br"].values, lo["alpha_br"].values)
    # the same bit-rock law at the same inputs: the mean weight on bit within 25 % over this start-up window
    # (15 % apart at 0.8 s; 0.3 % apart over the settled window, docs/multifidelity.md)
    np.testing.assert_allclose(lo["mean_weight_on_bit"].values, hi["mean_weight_on_bit"].values, rtol=0.25)


def test_a_useless_model_is_left_out_and_the_others_weighted(tmp_path):
    mf = _study(fidelities={"junk": {"model": sm.unrelated}, "cheap": {"model": sm.ishigami_low}},
                costs={"high": 1.0, "junk": 0.001, "cheap": 0.02}, budget=400.0)
    res = run_multifidelity(mf, tmp_path / "mf", scheduler="synchronous")
    a = res["allocation"]["allocations"][res["allocation"]["chosen"]]
    assert a["models"] == [0, 2]  # high and cheap; junk (column 1) out
    e = res["estimates"]["y"]
    assert e["models"] == [0, 2] and abs(e["estimate"] - TRUE_MEAN) < 3.0 * np.sqrt(e["realised_variance"])


def test_a_changed_target_allocates_again_from_the_same_pilot_and_other_models_are_refused(tmp_path):
    first = run_multifidelity(_study(budget=80.0), tmp_path / "mf", scheduler="synchronous")
    y_first = _open(tmp_path / "mf" / "high.zarr")["y"].values.copy()
    more = run_multifidelity(_study(budget=150.0), tmp_path / "mf", scheduler="synchronous")
    n1 = first["allocation"]["allocations"][first["allocation"]["chosen"]]["samples"]
    n2 = more["allocation"]["allocations"][more["allocation"]["chosen"]]["samples"]
    assert n2[0] > n1[0] and more["estimates"]["y"]["realised_variance"] < first["estimates"]["y"]["realised_variance"]
    y_more = _open(tmp_path / "mf" / "high.zarr")["y"].values
    assert y_more.size == 20 + n2[0] and y_first.size == 20 + n1[0]
    np.testing.assert_array_equal(y_more[:y_first.size], y_first)  # the store grew; what it held is kept
    with pytest.raises(ValueError, match="made for the models .* use another folder"):
        run_multifidelity(_study(pilot=24), tmp_path / "mf", scheduler="synchronous")


@pytest.mark.parametrize("stop, match", [(0.9, r"stop = 0.9 s must lie in \[transient \+ output_interval"),
                                         (0.5005, "stop = 0.5005 s is not an output time"),
                                         (0.1, r"stop = 0.1 s must lie in")])
def test_a_nested_window_outside_the_run_or_off_its_grid_is_refused_before_any_work(stop, match):
    base = Study(name="ds", random={"mu_fs": chaospy.Uniform(2.5e-4, 7.5e-4)}, n_samples=1, seed=2,
                 simulation={"n_elements": 8, "t_end": 0.8, "transient": 0.2, "output_interval": 1e-3})
    with pytest.raises(ValueError, match=match):
        MultifidelityStudy(base, fidelities={"short": {"stop": stop}}, quantities=["rop"], pilot=4, budget=10.0)


def test_a_lower_target_later_keeps_and_uses_every_sample_the_stores_hold(tmp_path):
    big = run_multifidelity(_study(budget=150.0), tmp_path / "mf", scheduler="synchronous")
    small = run_multifidelity(_study(budget=80.0), tmp_path / "mf", scheduler="synchronous")
    n_small = small["allocation"]["allocations"][small["allocation"]["chosen"]]["samples"]
    n_big = big["allocation"]["allocations"][big["allocation"]["chosen"]]["samples"]
    assert n_small[0] < n_big[0]  # the new allocation asks for fewer ...
    assert small["estimates"]["y"]["samples"] == n_big  # ... the estimate uses all the stores hold
    assert small["estimates"]["y"]["estimate"] == big["estimates"]["y"]["estimate"]


def test_the_first_quantity_chooses_the_allocation_not_the_stores(tmp_path):
    a, b = _study(quantities=["y", "noise"]), _study(quantities=["noise", "y"])
    assert a.fidelity_study("cheap", 0, 5).hash == b.fidelity_study("cheap", 0, 5).hash
    assert a.high_study(5).hash == b.high_study(5).hash


class _Died(BaseException):
    pass


def test_a_target_changed_after_a_kill_mid_estimation_finishes_the_pending_rows(tmp_path, monkeypatch):
    """The driver dies while it grows the high-fidelity store for one target (rows beyond the pilot
    pending); the next run has another, lower target: the pilot is read from its own rows (the pending ones
    are not its), the allocation is made again, the high-fidelity store keeps its size and its pending rows
    are finished, the cheap store grows only as far as the new target needs, and every row equals that of
    the same sample in an uninterrupted run."""
    from uqdrill.store import faults

    ref = tmp_path / "ref"
    run_multifidelity(_study(budget=120.0), ref, scheduler="synchronous")
    want = run_multifidelity(_study(budget=60.0), ref, scheduler="synchronous")

    state = {"high": False, "flushes": 0}
    real_run = runner.run

    def watching_run(study, *args, **kwargs):  # flushes counted only while the allocation grows high.zarr
        state["high"] = study.name.endswith("-high") and study.n_samples > 20
        return real_run(study, *args, **kwargs)

    def hook(name, detail):
        if state["high"] and name == "flush.write":
            state["flushes"] += 1
            if state["flushes"] == 3:
                raise _Died

    monkeypatch.setattr(runner, "run", watching_run)
    faults.set_hook(hook)
    try:
        with pytest.raises(_Died):
            run_multifidelity(_study(budget=120.0), tmp_path / "cut", scheduler="synchronous", batch_size=1,
                              flush_interval=0.0)
    finally:
        faults.set_hook(None)
    status = _open(tmp_path / "cut" / "high.zarr")["status"].values
    assert status.size > 20 and (status[:20] == 1).all() and (status[20:] == 0).any()  # pending rows beyond the pilot
    got = run_multifidelity(_study(budget=60.0), tmp_path / "cut", scheduler="synchronous")
    hi, lo = _open(tmp_path / "cut" / "high.zarr"), _open(tmp_path / "cut" / "cheap.zarr")
    assert (hi["status"].values == 1).all() and (lo["status"].values == 1).all()
    n_hi, n_lo = hi.sizes["realization"], lo.sizes["realization"]
    big = want["estimates"]["y"]["samples"]  # the sizes of the uninterrupted stores (grown for budget 120)
    small = got["allocation"]["allocations"][got["allocation"]["chosen"]]["samples"]
    assert n_hi == 20 + big[0] and n_lo == 20 + small[1] < 20 + big[1]
    for m, n in (("high", n_hi), ("cheap", n_lo)):  # row i is sample i, bit for bit
        a = _open(ref / f"{m}.zarr")
        for k in ("a", "b", "c", "y", "noise"):
            np.testing.assert_array_equal(a[k].values[:n], _open(tmp_path / "cut" / f"{m}.zarr")[k].values)
    e = got["estimates"]["y"]
    assert e["samples"] == [n_hi - 20, n_lo - 20]  # every sample the stores hold
    assert abs(e["estimate"] - TRUE_MEAN) < 3.0 * np.sqrt(e["realised_variance"])


def _ishigami_exceedance(t: float, n: int = 2_000_000) -> float:
    """P(Y > t) of the Ishigami function (the high model's noise, 0.01 N(0, 1), included), by plain
    Monte Carlo of the formula."""
    r = np.random.default_rng(7)
    a, b, c = (r.uniform(-PI, PI, n) for _ in range(3))
    y = np.sin(a) + 7.0 * np.sin(b) ** 2 + 0.1 * c**4 * np.sin(a) + 0.01 * r.standard_normal(n)
    return float(np.mean(y > t))


def test_exceedance_probabilities_with_matched_thresholds_and_without_pilot_exceedances(tmp_path, uninterrupted):
    """P(y > t) with the same samples as the mean: unbiased against the formula's probability; the cheap
    model's indicator at its matched threshold helps; a threshold the pilot never exceeds falls back to the
    high-fidelity samples with an exact binomial interval; the allocation and the stores do not change."""
    import shutil

    whole_dir, plain = uninterrupted  # the same stores: the exceedance is read from them, nothing runs again
    shutil.copytree(whole_dir, tmp_path / "exc")
    res = run_multifidelity(_study(exceedance={"y": [5.0, 16.0]}), tmp_path / "exc", scheduler="synchronous")
    assert res["allocation"]["allocations"] == plain["allocation"]["allocations"]
    assert res["estimates"]["y"] == plain["estimates"]["y"]
    e = res["estimates"]["P(y > 5)"]
    truth = _ishigami_exceedance(5.0)
    assert abs(e["estimate"] - truth) < 3.0 * np.sqrt(e["realised_variance"])
    assert e["interval"]["low"] < truth < e["interval"]["high"]
    assert e["thresholds"][0] == 5.0 and e["thresholds"][1] < 5.0  # the cheap model (6 sin^2 b) sits lower
    assert e["rho"][1] > 0.5 and e["method"] != "mc"
    rare = res["estimates"]["P(y > 16)"]  # about 1e-3: none in a 20-sample pilot
    assert rare["method"] == "mc" and rare["samples"][0] == res["estimates"]["y"]["samples"][0]
    assert rare["interval"]["low"] <= _ishigami_exceedance(16.0) <= rare["interval"]["high"]
    assert "| P(y > 5) |" in (tmp_path / "exc" / "report.md").read_text()
    with pytest.raises(ValueError, match=r"exceedance\['nope'\]: not one of the estimated quantities \(y, noise\)"):
        _study(exceedance={"nope": 1.0})
    with pytest.raises(ValueError, match=r"exceedance\['y'\] = nan: a finite threshold"):
        _study(exceedance={"y": float("nan")})


def test_report_and_status_of_a_multifidelity_folder(tmp_path, uninterrupted, capsys):
    """`uqdrill report FOLDER.mf` writes report.md and report.html from estimates.json (no study file) and
    prints the estimates; `uqdrill status FOLDER.mf --verify` shows every store and the phase; a folder
    without estimates, or with a damaged estimates.json, is one clear error."""
    import shutil

    from uqdrill.cli import main

    whole_dir, whole = uninterrupted
    d = tmp_path / "ish.mf"
    shutil.copytree(whole_dir, d)
    (d / "report.md").unlink()
    assert main(["report", str(d)]) == 0
    out = capsys.readouterr().out
    assert f"{whole['estimates']['y']['estimate']:.6g}" in out and "report.html" in out
    page = (d / "report.html").read_text()
    assert "<h2>Estimates</h2>" in page and "<td class=\"l\">y</td>" in page and "fell back" in page
    assert "## Allocation" in (d / "report.md").read_text()
    assert main(["status", str(d), "--verify"]) == 0
    out = capsys.readouterr().out
    assert "phase estimated" in out and "== high" in out and "== cheap" in out and "no damage" in out
    (d / "estimates.json").write_text('{"allocation": {}}')
    assert main(["report", str(d)]) != 0
    assert "estimates.json: not the estimates of a multifidelity study" in capsys.readouterr().err
    (d / "estimates.json").unlink()
    assert main(["report", str(d)]) != 0
    assert "has no estimates yet (its allocation phase is not finished)" in capsys.readouterr().err
