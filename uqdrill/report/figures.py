"""Report figures (matplotlib, Agg backend), returned as PNG bytes.

Curves against N are drawn at about 400 log-spaced sample sizes and scatter
plots show at most 4000 randomly chosen points, so figure cost and size do not
grow with the number of realisations (statistics use all of them).
"""

from __future__ import annotations

import io
import math
import textwrap
from typing import Any, Mapping

import matplotlib

matplotlib.use("Agg")  # no display: must precede pyplot
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402
from scipy import stats as _st  # noqa: E402

from matplotlib import ticker  # noqa: E402

from uqdrill import stats as S  # noqa: E402
from uqdrill.store.reader import status_codes  # noqa: E402
from uqdrill.store.schema import Rule, Status  # noqa: E402

__all__ = [
    "to_png",
    "convergence_figure",
    "distribution_figure",
    "scatter_figure",
    "series_figure",
    "N_CURVE_POINTS",
    "SCATTER_MAX_POINTS",
    "legible_log_axis",
]

N_CURVE_POINTS = 400
SCATTER_MAX_POINTS = 4000
MAX_SCATTER_PANELS = 12
MAX_PMF_BARS = 60


def to_png(fig, dpi: int = 80) -> bytes:
    """Render and close a figure."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()


def _label(name: str, units: str) -> str:
    return f"{name} [{units}]" if units else name


def legible_log_axis(axis) -> None:
    """Labels at the decades only (matplotlib labels minor ticks of an axis spanning less than a few
    decades, and they overlap); an axis spanning less than two decades is labelled at 1, 2 and 5 times
    them. Minor ticks stay, unlabelled."""
    lo, hi = sorted(axis.get_view_interval())
    narrow = lo > 0 and math.log10(hi / lo) < 2
    axis.set_major_locator(ticker.LogLocator(base=10, subs=(1.0, 2.0, 5.0) if narrow else (1.0,), numticks=12))
    # plain numbers (2, 5, 10, 20; 0.02, 0.05) on a narrow axis, powers of ten on a wide one
    axis.set_major_formatter(ticker.FuncFormatter(lambda x, _: f"{x:g}") if narrow
                             else ticker.LogFormatterSciNotation())
    axis.set_minor_locator(ticker.LogLocator(base=10, subs=np.arange(2, 10) * 1.0, numticks=12))
    axis.set_minor_formatter(ticker.NullFormatter())


def _settle_ylim(ax, rm, qmc: bool) -> None:
    """y range from N >= 20 (the band at N = 2..5 is huge and hides the settling)."""
    n = rm["n"]
    sel = n >= min(20, int(n[-1]))
    parts = [rm["mean"][sel]] + ([] if qmc else [rm["low"][sel], rm["high"][sel]])
    y = np.concatenate(parts)
    y = y[np.isfinite(y)]
    if y.size and np.ptp(y) > 0:
        pad = 0.08 * np.ptp(y)
        ax.set_ylim(y.min() - pad, y.max() + pad)


def convergence_figure(ds: xr.Dataset, name: str, d: Mapping[str, Any], *, dpi: int = 80) -> bytes:
    """2x2: running mean with its band, conv(N), standard error vs N (log-log, N^-1/2 line),
    batch means (iid) or replicate means (QMC)."""
    v, idx = S.ok_values(ds, name, return_index=True)
    level = d["level"]
    pct = f"{100 * level:g} %"
    units = d.get("units", "")
    fig, ax = plt.subplots(2, 2, figsize=(10, 6.4))
    a0, a1, a2, a3 = ax.ravel()
    info = S.sampling_info(ds)
    qmc = info["qmc"]
    rm = S.running_mean(v, level=level, n_points=N_CURVE_POINTS)
    if v.size == 0:
        for a in ax.ravel():
            a.text(0.5, 0.5, "no usable realisation", ha="center", va="center", transform=a.transAxes)
        fig.suptitle(name)
        return to_png(fig, dpi)
    a0.plot(rm["n"], rm["mean"], color="C0", lw=1.2, label="running mean")
    if not qmc:
        a0.fill_between(rm["n"], rm["low"], rm["high"], color="C0", alpha=0.25, lw=0, label=f"{pct} band (CLT)")
    else:
        rc = S.replicate_convergence(v, info["replicate"][idx], level=level, n_points=N_CURVE_POINTS,
                                     powers_of_two=info["rule"] == Rule.SOBOL)
        if rc["n"].size:
            a0.fill_between(rc["n"], rc["low"], rc["high"], color="C1", alpha=0.3, lw=0,
                            label=f"{pct} band over replicates")
        a0.text(0.02, 0.02, "QMC: CLT band not valid, not shown", transform=a0.transAxes, fontsize=8)
    if d.get("ci_low") is not None and d.get("ci_high") is not None:
        a0.axhline(d["ci_low"], color="k", ls=":", lw=0.8)
        a0.axhline(d["ci_high"], color="k", ls=":", lw=0.8, label=f"final {pct} interval")
    a0.set_xscale("log")
    _settle_ylim(a0, rm, qmc)
    legible_log_axis(a0.xaxis)
    a0.set_xlabel("N (realisations)")
    a0.set_ylabel(_label(name, units))
    a0.set_title("running mean")
    a0.legend(fontsize=8, loc="best")

    cv_ = S.conv(ds, name, n_points=N_CURVE_POINTS)
    a1.plot(cv_["n"], cv_["conv"], color="C2")
    a1.axhline(cv_["plateau"], color="k", ls=":", lw=0.8)
    a1.set_xscale("log")
    legible_log_axis(a1.xaxis)
    a1.set_xlabel("N")
    a1.set_ylabel("conv(N)")
    a1.set_title(r"conv(N) = $\sqrt{\frac{1}{N}\sum_n Q_n^2}$ (plateau $\approx\sqrt{E Q^2}$)", fontsize=10)

    if qmc:
        rc = S.replicate_convergence(v, info["replicate"][idx], level=level, n_points=N_CURVE_POINTS,
                                     powers_of_two=info["rule"] == Rule.SOBOL)
        n_se, se, ref = rc["n"], rc["se"], rc["reference"]
        lab = "standard error over replicates" + (" (k = 2^j points each)" if info["rule"] == Rule.SOBOL else "")
    else:
        sc = S.standard_error_curve(v, n_points=N_CURVE_POINTS)
        n_se, se, ref = sc["n"], sc["se"], sc["reference"]
        lab = "standard error s/√N"
    good = np.isfinite(se) & (se > 0)
    if good.any():
        a2.loglog(n_se[good], se[good], color="C3", marker="." if qmc else None, label=lab)
        a2.loglog(n_se[good], ref[good], color="k", ls="--", lw=0.8, label=r"$\propto N^{-1/2}$")
        a2.legend(fontsize=8)
        legible_log_axis(a2.xaxis)
        legible_log_axis(a2.yaxis)
    a2.set_xlabel("N")
    a2.set_ylabel("standard error of the mean")
    a2.set_title("standard error against N")

    if qmc:
        reps = d.get("replicate_means") or []
        a3.plot(np.arange(len(reps)), reps, "o", color="C1", ms=4)
        a3.set_xlabel("replicate")
        a3.set_title(f"replicate means (R = {len(reps)})")
    else:
        bm = S.batch_means(v, level=level)
        a3.plot(np.arange(len(bm["means"])), bm["means"], "o", color="C0", ms=4)
        a3.set_xlabel("batch (index order)")
        p = bm.get("pvalue", float("nan"))
        a3.set_title(f"{bm['n_batches']} batch means (iid check p = {p:.2g})")
    if d.get("mean") is not None:
        a3.axhline(d["mean"], color="k", lw=0.8)
    if d.get("ci_low") is not None and d.get("ci_high") is not None:
        a3.axhspan(d["ci_low"], d["ci_high"], color="k", alpha=0.1)
    a3.set_ylabel(_label(name, units))
    fig.suptitle(f"convergence of {name} (n = {v.size}, rule {info['rule']})")
    fig.tight_layout()
    return to_png(fig, dpi)


def distribution_figure(ds: xr.Dataset, name: str, d: Mapping[str, Any], *, dpi: int = 80) -> bytes:
    """KDE over a histogram for continuous quantities; PMF with intervals (and the Poisson
    PMF of the same mean) for integer counts."""
    v = S.ok_values(ds, name)
    units = d.get("units", "")
    fig, a = plt.subplots(figsize=(6.4, 4))
    if v.size == 0:
        a.text(0.5, 0.5, "no usable realisation", ha="center", va="center", transform=a.transAxes)
    elif d.get("kind") == "count" and np.ptp(v) > MAX_PMF_BARS:
        # wide range of counts: integer-aligned histogram (each bin a sum of PMF values)
        width = int(np.ceil((np.ptp(v) + 1) / MAX_PMF_BARS))
        edges = np.arange(v.min() - 0.5, v.max() + width + 0.5, width)
        a.hist(v, bins=edges, density=True, color="C0", alpha=0.7, label=f"PMF grouped by {width}")
        m = float(np.mean(v))
        k = np.arange(int(v.min()), int(v.max()) + 1)
        a.plot(k, _st.poisson.pmf(k, m), color="C3", lw=0.8, label=f"Poisson({m:.3g})")
        di = d.get("dispersion_index")
        a.set_title(f"PMF of {name} (n = {v.size}" + (f", var/mean = {di:.3g})" if di is not None else ")"))
        a.set_xlabel(_label(name, units))
        a.set_ylabel("probability per count")
        a.legend(fontsize=8)
    elif d.get("kind") == "count":
        pm = S.pmf(v, level=d["level"])
        x = pm["values"]
        yerr = np.clip(np.vstack([pm["prob"] - pm["low"], pm["high"] - pm["prob"]]), 0, None)
        a.bar(x, pm["prob"], width=0.8, color="C0", alpha=0.7, label="empirical PMF")
        a.errorbar(x, pm["prob"], yerr=yerr, fmt="none", ecolor="k", lw=0.8, capsize=2,
                   label=f"{100 * d['level']:g} % Wilson intervals")
        m = float(np.mean(v))
        if m > 0:
            k = np.arange(0, int(x.max()) + 1)
            a.plot(k, _st.poisson.pmf(k, m), "o--", color="C3", ms=3, lw=0.8, label=f"Poisson({m:.3g})")
        di = d.get("dispersion_index")
        a.set_title(f"PMF of {name} (n = {v.size}, var/mean = {di:.3g})" if di is not None
                    else f"PMF of {name} (n = {v.size})")
        a.set_xlabel(_label(name, units))
        a.set_ylabel("probability")
        a.legend(fontsize=8)
    else:
        h = S.histogram(v)
        a.stairs(h["values"], h["edges"], fill=True, alpha=0.3, color="C0", label="histogram")
        try:
            k = S.kde(v)
            sub = "" if k["n_used"] == k["n"] else f", KDE on {k['n_used']} of {k['n']}"
            a.plot(k["grid"], k["density"], color="C0", lw=1.5, label=f"KDE (bw {k['bandwidth']:.3g}{sub})")
        except ValueError as exc:
            a.text(0.5, 0.9, f"no KDE: {exc}", ha="center", transform=a.transAxes, fontsize=8)
        qs = [q for q in d.get("quantiles", []) if q.get("value") is not None]
        for i, q in enumerate(qs):
            a.axvline(q["value"], color="k", ls=":", lw=0.8,
                      label=("quantiles " + ", ".join(f"{100 * q['p']:g} %" for q in qs)) if i == 0 else None)
        a.set_title(f"PDF of {name} (n = {v.size})")
        a.set_xlabel(_label(name, units))
        a.set_ylabel("density")
        a.legend(fontsize=8)
    fig.tight_layout()
    return to_png(fig, dpi)


def scatter_figure(ds: xr.Dataset, name: str, d: Mapping[str, Any], *, dpi: int = 80, seed: int = 0) -> bytes | None:
    """The quantity against each random input, Spearman rho in each title (None without inputs)."""
    inputs = S.input_names(ds)
    if not inputs:
        return None
    rc = d.get("rank_correlations") or S.rank_correlations(ds, name)
    if len(inputs) > MAX_SCATTER_PANELS:  # keep the strongest rank correlations
        inputs = sorted(inputs, key=lambda k: -abs(rc[k]["rho"] or 0))[:MAX_SCATTER_PANELS]
    v, idx = S.ok_values(ds, name, return_index=True)
    failed = np.flatnonzero(status_codes(ds) == Status.FAILED)
    if v.size > SCATTER_MAX_POINTS:
        pick = np.sort(np.random.default_rng(seed).choice(v.size, SCATTER_MAX_POINTS, replace=False))
    else:
        pick = np.arange(v.size)
    ncol = min(4, len(inputs))
    nrow = math.ceil(len(inputs) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 2.8 * nrow), squeeze=False, sharey=True)
    for a, inp in zip(axes.ravel(), inputs):
        x = np.asarray(ds[inp].values, dtype=float)[idx]
        a.plot(x[pick], v[pick], ".", ms=2, alpha=0.5, color="C0", rasterized=True, label=f"ok ({v.size})")
        if failed.size:  # where the failed realisations' inputs lie, on a rug at the foot of the panel
            a.plot(np.asarray(ds[inp].values, dtype=float)[failed], np.full(failed.size, 0.03), "x", ms=4,
                   color="C3", alpha=0.7, transform=a.get_xaxis_transform(), label=f"failed ({failed.size})",
                   gid="failed")
            a.legend(fontsize=7, loc="upper right", handletextpad=0.2, borderpad=0.3)
        r = rc.get(inp, {})
        rho = r.get("rho")
        a.set_title(f"Spearman ρ = {rho:.2f}" if rho is not None else "ρ undefined", fontsize=9)
        a.set_xlabel(_label(inp, ds[inp].attrs.get("units", "")), fontsize=9)
        a.xaxis.set_major_locator(ticker.MaxNLocator(nbins=4))
        a.tick_params(axis="x", labelsize=8, labelrotation=30)
    for a in axes[:, 0]:
        a.set_ylabel(_label(name, d.get("units", "")))
    for a in axes.ravel()[len(inputs):]:
        a.set_visible(False)
    shown = "" if pick.size == v.size else f" ({pick.size} of {v.size} points shown)"
    lost = f"; × failed ({failed.size}), at their inputs" if failed.size else ""
    # wrapped to the figure's width (a one-panel figure is 3.2 in wide): about 12 characters an inch at 10 pt
    fig.suptitle(textwrap.fill(f"{name} against the random inputs{shown}{lost}", width=int(12 * 3.2 * ncol)),
                 fontsize=10)
    fig.tight_layout()
    return to_png(fig, dpi)


def series_figure(ds: xr.Dataset, name: str, env: xr.Dataset, *, dpi: int = 80) -> bytes:
    """Envelope (mean, 5-95 % band, a few realisations) and conv(N) of a kept series."""
    dim = env.attrs["grid_dim"]
    g = env[dim].values if dim in env.coords else np.arange(env.sizes[dim])
    units = ds[name].attrs.get("units", "")
    gunits = ds[dim].attrs.get("units", "") if dim in ds.coords else ""
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(11, 3.8), gridspec_kw={"width_ratios": [2, 1]})
    if "examples" in env:
        for row in env["examples"].values:
            a0.plot(g, row, color="0.6", lw=0.5)
    if "q05" in env and "q95" in env:
        a0.fill_between(g, env["q05"].values, env["q95"].values, color="C0", alpha=0.3, lw=0, label="5–95 %")
    a0.plot(g, env["mean"].values, color="C0", lw=1.5, label="mean")
    a0.set_xlabel(_label(dim, gunits))
    a0.set_ylabel(_label(name, units))
    a0.set_title(f"envelope of {name} (n = {env.attrs['n_realizations']}; grey: first realisations)")
    a0.legend(fontsize=8)
    c = S.conv(ds, name, n_points=N_CURVE_POINTS)
    a1.plot(c["n"], c["conv"], color="C2")
    a1.set_xscale("log")
    legible_log_axis(a1.xaxis)
    a1.set_xlabel("N")
    a1.set_title(r"conv(N) = $\sqrt{\frac{1}{N}\sum_n \int Q_n^2\,d%s}$" % (dim if len(dim) == 1 else "t"))
    fig.tight_layout()
    return to_png(fig, dpi)
