"""The report's figures, checked on the matplotlib Figure objects (drawn with the Agg renderer): no two
visible labels overlap (log-axis tick labels, scatter tick labels, axis labels, titles), every title lies
inside its figure, and the failed realisations are drawn where their inputs lie, counted in the legend."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from uqdrill.report import build_report
from uqdrill.report import figures as F
from uqdrill.store.schema import Status
from uqdrill.store.synthetic import write_store

N = 600


def _texts(fig):
    """(description, window extent) of every visible, non-empty label of the figure."""
    r = fig.canvas.get_renderer()
    out = []
    if fig._suptitle is not None and fig._suptitle.get_text():
        out.append(("suptitle", fig._suptitle.get_window_extent(r)))
    for i, a in enumerate(fig.axes):
        if not a.get_visible():
            continue
        items = [("title", t) for t in (a.title, a._left_title, a._right_title)]
        items += [("xlabel", a.xaxis.label), ("ylabel", a.yaxis.label)]
        for axis, tag in ((a.xaxis, "x"), (a.yaxis, "y")):
            for which in ("major", "minor"):
                items += [(f"{tag} {which} tick", t) for t in _drawn(axis, which)]
        for kind, t in items:
            if t.get_visible() and t.get_text().strip():
                out.append((f"axes {i} {kind} {t.get_text()!r}", t.get_window_extent(r)))
    return out


def _drawn(axis, which="major"):
    """The tick labels an axis draws: those of its ticks inside the view."""
    lo, hi = sorted(axis.get_view_interval())
    tol = 1e-9 * max(abs(lo), abs(hi))
    k = 0 if axis.axis_name == "x" else 1
    return [t for t in axis.get_ticklabels(which=which) if lo - tol <= t.get_position()[k] <= hi + tol]


def layout_problems(fig) -> list[str]:
    fig.canvas.draw()
    texts = _texts(fig)
    box = fig.bbox
    probs = [f"{k} outside the figure" for k, b in texts
             if b.x0 < box.x0 - 1 or b.x1 > box.x1 + 1 or b.y0 < box.y0 - 1 or b.y1 > box.y1 + 1]
    for (k1, b1), (k2, b2) in itertools.combinations(texts, 2):
        # a shared overlap of more than a pixel each way (labels that merely touch are legible)
        if min(b1.x1, b2.x1) - max(b1.x0, b2.x0) > 1 and min(b1.y1, b2.y1) - max(b1.y0, b2.y0) > 1:
            probs.append(f"{k1} overlaps {k2}")
    return probs


@pytest.fixture(scope="module")
def figures(tmp_path_factory):
    """The figures of the report of a store with failures, inputs in awkward SI ranges (the tick labels of
    v0 in m/s are long) and a count quantity; the Figure objects are kept as to_png receives them."""
    rng = np.random.default_rng(3)
    inputs = {"v0": rng.uniform(1.1e-3, 1.9e-3, N), "gamma_br": rng.uniform(8e4, 1.2e5, N),
              "mu_fs": rng.uniform(0.2, 0.4, N), "k_fs1": rng.uniform(1e8, 9e8, N),
              "bit_velocity_eps": rng.uniform(1.1e-4, 1.9e-4, N)}
    rop = inputs["v0"] * (1.0 + 0.1 * rng.standard_normal(N))
    status = np.where(inputs["mu_fs"] > 0.37, Status.FAILED, Status.OK)
    status[-20:] = Status.PENDING  # pending rows are not failed ones
    store = write_store(tmp_path_factory.mktemp("figs") / "figs.zarr", inputs=inputs,
                        qois={"rop": rop, "n_shocks": rng.poisson(4.0, N).astype(float),
                              "mean_torque_on_bit": 2e3 + 300 * rng.standard_normal(N)},
                        status=status, units={"v0": "m/s", "gamma_br": "N", "mu_fs": "1", "k_fs1": "N/m",
                                              "bit_velocity_eps": "m/s",
                                              "rop": "m/s", "n_shocks": "1", "mean_torque_on_bit": "N m"},
                        study={"model": "uqdrill.physics.model.DrillstringModel"})
    kept = []
    real = F.to_png

    def spy(fig, dpi=80):
        fig.canvas.draw()
        kept.append((fig, layout_problems(fig), _failed_overlays(fig)))
        return real(fig, dpi)

    # and a store with one input (one narrow scatter panel) and few realisations (log axes under two decades)
    a = rng.uniform(0, 1, 60)
    one = write_store(tmp_path_factory.mktemp("one") / "one.zarr", inputs={"a": a}, qois={"y": 2 * a},
                      status=np.where(a > 0.6, Status.FAILED, Status.OK))
    # and a QMC store (8 scrambled Sobol' replicates of 64 points): the replicate standard-error panel
    from scipy.stats import qmc

    u = np.vstack([qmc.Sobol(2, scramble=True, seed=r).random(64) for r in range(8)])
    sob = write_store(tmp_path_factory.mktemp("qmc") / "qmc.zarr", inputs={"x1": u[:, 0], "x2": u[:, 1]},
                      qois={"y": np.exp(u[:, 0] + u[:, 1])}, rule="sobol", replicate=np.repeat(np.arange(8), 64))
    mp = pytest.MonkeyPatch()
    mp.setattr(F, "to_png", spy)
    try:
        build_report(store, out=tmp_path_factory.mktemp("rep"), n_resamples=99)
        n_main = len(kept)
        build_report(one, out=tmp_path_factory.mktemp("rep1"), n_resamples=99)
        build_report(sob, out=tmp_path_factory.mktemp("rep2"), n_resamples=99)
    finally:
        mp.undo()
    return {"kept": kept, "main": kept[:n_main], "inputs": inputs, "status": status}


def _failed_overlays(fig):
    return [ln for a in fig.axes for ln in a.lines if ln.get_gid() == "failed"]


def test_no_label_overlaps_and_every_title_inside_its_figure(figures):
    assert len(figures["kept"]) >= 15  # convergence, distribution and scatter of each of the 3 + 1 + 1 quantities
    bad = {fig._suptitle.get_text() if fig._suptitle else fig.axes[0].get_title(): p
           for fig, p, _ in figures["kept"] if p}
    assert not bad, json.dumps(bad, indent=1)


def test_log_axes_label_the_decades_not_every_minor_tick(figures):
    logs = [ax for fig, _, _ in figures["kept"] for a in fig.axes
            for ax, scale in ((a.xaxis, a.get_xscale()), (a.yaxis, a.get_yscale())) if scale == "log"]
    assert sum(1 for ax in logs if ax.axis_name == "y") >= 5, "no standard-error panel on log axes"
    for ax in logs:
        assert not any(t.get_text() for t in _drawn(ax, "minor"))
        assert sum(1 for t in _drawn(ax) if t.get_text()) >= 2  # still readable: two labels at least


def test_failed_realisations_drawn_at_their_inputs_and_counted(figures):
    failed = figures["status"] == Status.FAILED
    scatters = [(fig, ov) for fig, _, ov in figures["main"] if ov]
    assert len(scatters) == 3  # one scatter figure per quantity
    for fig, overlays in scatters:
        assert len(overlays) == 5  # one per input panel
        assert "failed (%d)" % failed.sum() in fig._suptitle.get_text()
        for a in fig.axes:
            ov = [ln for ln in a.lines if ln.get_gid() == "failed"]
            if not ov:
                continue
            name = a.get_xlabel().split(" [")[0]
            x = np.sort(ov[0].get_xdata())
            want = figures["inputs"][name][failed]
            want = want * {"v0": 3600.0, "gamma_br": 1e-3}.get(name, 1.0)  # shown in m/h and kN
            np.testing.assert_allclose(x, np.sort(want), rtol=1e-12)
            labels = [t.get_text() for t in a.get_legend().get_texts()]
            assert f"failed ({failed.sum()})" in labels


def test_the_check_sees_labels_that_run_together_and_a_title_cut_off():
    """The check fails on what this report drew before: default tick labels of narrow panels, a long title."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(6.4, 2.0), sharey=True)
    for a in axes:
        a.plot(np.linspace(1.1e-4, 1.9e-4, 5), np.arange(5), ".")
    axes[0].set_title("a title far too long to fit into this figure, " * 2)
    p = layout_problems(fig)
    plt.close(fig)
    assert any("title" in x and "outside the figure" in x for x in p)
    assert any("x major tick" in x and "overlaps" in x for x in p)
