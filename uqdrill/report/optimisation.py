"""The report's robust-optimisation section (design stores): maps, optimum, interval, convergence.

Self-contained like :mod:`uqdrill.report.sensitivity`: :func:`optimisation_summary` computes what
summary.json holds under ``"optimisation"`` (None for a store without design variables),
:func:`optimisation_figures` draws the maps of the objective and constraints over the design space
(contours of the surrogates, grid estimates, infeasible region hatched, the optimum and its interval
marked; the interval half-widths of the grid estimates) and the convergence of the optimum with N,
:func:`optimisation_html` renders the section. The solver is :mod:`uqdrill.stats.optimisation`.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from .markup import esc as _e
from .markup import img as _img
from .markup import table as _table

__all__ = ["optimisation_summary", "optimisation_figures", "optimisation_html", "described_rows", "LOO_WARN"]

#: the leave-one-out error of a surrogate, relative to the half-width at the optimum, above which the
#: report warns that the interpolation between grid points may move the optimum by as much as the sampling
LOO_WARN = 0.5


def _num(x: Any, nd: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{x:.{nd}g}" if isinstance(x, (float, np.floating)) else _e(x)


def optimisation_summary(ds, *, level: float = 0.95, n_bootstrap: int = 200, convergence_bootstrap: int = 50,
                         seed: int = 0) -> dict[str, Any] | None:
    """{"result": OptimumResult.as_dict(), "points": [...], "convergence": [...], ...}; None for other stores.

    ``_result`` (not JSON) keeps the solver's result for the figures."""
    from uqdrill.stats.optimisation import optimise, optimum_convergence
    from uqdrill.store import reader

    info = reader.design_info(ds)
    if info is None:
        return None
    out: dict[str, Any] = {"variables": info["names"], "bounds": info["bounds"].tolist(), "shape": info["shape"],
                           "n_points": info["n_points"],
                           "units": {k: ds[k].attrs.get("units", "") for k in info["names"]}}
    try:
        r = optimise(ds, level=level, n_bootstrap=n_bootstrap, seed=seed)
    except ValueError as exc:
        out["error"] = str(exc)
        return out
    out["result"] = r.as_dict()
    est = r.estimates
    keys = ["objective", *(f"constraint_{j}" for j in range(len(r.problem.constraints)))]
    out["points"] = [{**{k: float(est[k].values[d]) for k in info["names"]},
                      **{key: float(est[key].values[d]) for key in keys},
                      **{f"{key}_half_width": float(est[f"{key}_half_width"].values[d]) for key in keys},
                      "n_ok": int(est.n_ok.values[d]), "n_failed": int(est.n_failed.values[d])}
                     for d in range(info["n_points"])]
    out["labels"] = {"objective": r.problem.objective.label(),
                     **{f"constraint_{j}": c.label() for j, c in enumerate(r.problem.constraints)}}
    out["display"], out["display_labels"] = _display(ds, info["names"], r.problem)
    out["convergence"] = optimum_convergence(ds, r.problem, n_bootstrap=convergence_bootstrap, level=level, seed=seed)
    pts = np.asarray(info["points"])
    span = np.where(info["bounds"][:, 1] > info["bounds"][:, 0], info["bounds"][:, 1] - info["bounds"][:, 0], 1.0)
    out["describe_point"] = int(np.argmin((((pts - r.x) / span) ** 2).sum(axis=1)))
    out["verdict"] = _verdict(out)
    out["_result"] = r
    return out


def _samples(r: Mapping[str, Any], where: str) -> str:
    """The common-random-numbers samples the estimates rest on: those finished at each design point
    where the store is not complete (a run stopped half-way), else the store's."""
    n, done = r["n_samples"], r.get("n_ok_per_point")
    if done and done[1] < n:
        k = f"{done[0]:,}" if done[0] == done[1] else f"{done[0]:,}-{done[1]:,}"
        if where == "verdict":
            return f"the CRN samples finished: {k} per design point (of {n:,} in the store)"
        return f"{k} finished common-random-numbers samples per design point (of {n:,} in the store)"
    return f"{n:,} CRN samples" if where == "verdict" else f"{n:,} common-random-numbers samples each"


def _display(ds, names, problem) -> tuple[dict[str, dict[str, Any]], dict[str, str]]:
    """Display unit and factor of every design variable, of the objective and of each constraint (a
    probability has none), and their labels with the bounds in display units."""
    from .units import display_table

    table = display_table(ds)

    def of(name):
        t = table.get(name) or {}
        return {"units": t.get("units", ""), "factor": float(t.get("factor", 1.0))}

    def stat(st):
        return {"units": "", "factor": 1.0} if st.is_probability else of(st.quantity)

    def label(st, d):
        p = st.params
        if st.is_probability:
            u, f = of(st.quantity)["units"], of(st.quantity)["factor"]
            return f"P({st.quantity} > {p['threshold'] * f:g}{(' ' + u) if u else ''})"
        return st.label() + (f" [{d['units']}]" if d["units"] else "")

    disp = {k: of(k) for k in names}
    disp["objective"] = stat(problem.objective)
    labels = {"objective": label(problem.objective, disp["objective"])}
    for j, c in enumerate(problem.constraints):
        d = disp[f"constraint_{j}"] = stat(c.statistic)
        s_ = label(c.statistic, d)
        lo = None if c.lower is None else c.lower * d["factor"]
        hi = None if c.upper is None else c.upper * d["factor"]
        labels[f"constraint_{j}"] = (f"{lo:g} <= {s_} <= {hi:g}" if lo is not None and hi is not None
                                     else f"{s_} <= {hi:g}" if hi is not None else f"{s_} >= {lo:g}")
    return disp, labels


def shown(o: Mapping[str, Any]) -> dict[str, Any]:
    """The optimisation result (o["result"]) with the optimum, intervals, values and constraints in display
    units and their labels, for the report and the command line."""
    import copy

    r = copy.deepcopy(o["result"])
    disp = o.get("display") or {}
    lab = {**(o.get("labels") or {}), **(o.get("display_labels") or {})}

    def f(k):
        return float((disp.get(k) or {}).get("factor", 1.0))

    def sc(x, k):
        return x * f(k) if isinstance(x, (int, float)) and not isinstance(x, bool) else x

    for k in o["variables"]:
        r["optimum"][k] = sc(r["optimum"][k], k)
        r["optimum_interval"][k] = [sc(x, k) for x in r["optimum_interval"][k]]
        if r.get("grid_optimum"):
            r["grid_optimum"][k] = sc(r["grid_optimum"][k], k)
    r["value"] = sc(r["value"], "objective")
    r["value_interval"] = [sc(x, "objective") for x in r["value_interval"]]
    r["grid_value"] = sc(r.get("grid_value"), "objective")
    for j, c in enumerate(r["constraints"]):
        key = f"constraint_{j}"
        c["value"] = sc(c["value"], key)
        c["interval"] = [sc(x, key) for x in c["interval"]]
        c["label"] = lab.get(key, c["label"])
    r["labels"] = lab
    r["units"] = {k: (disp.get(k) or {}).get("units", (o.get("units") or {}).get(k, "")) for k in o["variables"]}
    r["units"]["objective"] = (disp.get("objective") or {}).get("units", "")
    return r


def _x(v, f):
    return v * f if isinstance(v, (int, float)) and not isinstance(v, bool) else v


def _verdict(o: Mapping[str, Any]) -> str:
    r = shown(o)
    names, lvl = o["variables"], f"{100 * r['level']:g} %"
    u = r["units"]
    where = ", ".join(f"{k} = {_num(r['optimum'][k])} {u[k]} [{_num(r['optimum_interval'][k][0])}, "
                      f"{_num(r['optimum_interval'][k][1])}]" for k in names)
    act = [c["label"] for c in r["constraints"] if c["active"]]
    txt = (f"optimum of {r['labels']['objective']} ({r['problem']['objective']['sense']}): {where}; value "
           f"{_num(r['value'])} {u['objective']} [{_num(r['value_interval'][0])}, {_num(r['value_interval'][1])}] "
           f"({lvl}, bootstrap over {_samples(r, 'verdict')}); active constraints: "
           f"{', '.join(act) if act else 'none'}")
    if not r["feasible"]:
        txt = "warning: no feasible design found (the least infeasible point is reported); " + txt
    loo = (r.get("surrogate") or {}).get("leave_one_out") or {}
    rough = [r["labels"].get(k, k) for k, v in loo.items()
             if isinstance(v.get("ratio"), float) and v["ratio"] > LOO_WARN]
    if rough:
        txt += (f"; note: the surrogate's leave-one-out error exceeds {LOO_WARN:g} x the half-width at the optimum for "
                f"{', '.join(rough)} (interpolation error between grid points, or the noise of the estimates it "
                "interpolates: a finer grid or more samples)")
    return txt


def described_rows(full, opt: Mapping[str, Any] | None):
    """The rows whose statistics the rest of the report describes: for a design store, those of the grid
    point nearest to the optimum (every design point would mix different designs); else all."""
    from uqdrill.store.schema import REALIZATION

    if not opt or "describe_point" not in opt:
        return full
    keep = np.flatnonzero(np.asarray(full["design_point"].values) == opt["describe_point"])
    return full.isel({REALIZATION: keep})


def optimisation_figures(opt: Mapping[str, Any] | None, *, dpi: int = 80) -> dict[str, bytes]:
    """{"maps": PNG, "half_widths": PNG, "convergence": PNG} (only those that apply)."""
    if not opt or "result" not in opt:
        return {}
    import matplotlib.pyplot as plt

    from .figures import to_png

    r = opt["_result"]
    names = opt["variables"]
    keys = ["objective", *(f"constraint_{j}" for j in range(len(r.problem.constraints)))]
    disp = opt.get("display") or {}
    labels = {**opt["labels"], **(opt.get("display_labels") or {})}
    kfac = {k: float((disp.get(k) or {}).get("factor", 1.0)) for k in keys}

    # maps for one or two design variables; with more, only the convergence figure (the tables hold the rest)
    surf = r.surface(61 if len(names) == 2 else 201) if len(names) <= 2 else {"axes": []}
    surf = {k: (v * kfac[k.removesuffix("_half_width")] if k.removesuffix("_half_width") in kfac and v is not None
                else v) for k, v in surf.items()}
    fac = np.array([float((disp.get(k) or {}).get("factor", 1.0)) for k in names])
    unit = [(disp.get(k) or {}).get("units", opt["units"].get(k, "")) for k in names]
    pts = np.array([[p[k] for k in names] for p in opt["points"]]) * fac
    xopt = np.asarray(r.x) * fac
    xint = np.asarray(r.x_interval) * fac[:, None]
    surf["axes"] = [a * f for a, f in zip(surf["axes"], fac)]
    figs: dict[str, bytes] = {}
    ncol = len(keys)
    if len(names) == 2:
        X, Y = np.meshgrid(surf["axes"][0], surf["axes"][1], indexing="ij")
        for kind in ("maps", "half_widths"):
            fig, axes = plt.subplots(1, ncol, figsize=(4.6 * ncol, 4.0), squeeze=False)
            for a, key in zip(axes[0], keys):
                Z = surf[key] if kind == "maps" else surf.get(f"{key}_half_width")
                if Z is None:
                    a.set_visible(False)
                    continue
                cs = a.contourf(X, Y, Z, levels=14, cmap="viridis" if kind == "maps" else "magma")
                fig.colorbar(cs, ax=a, shrink=0.85)
                if kind == "maps" and key != "objective":
                    c = r.problem.constraints[int(key.split("_")[1])]
                    for b in (c.lower, c.upper):
                        if b is not None:
                            a.contour(X, Y, Z, levels=[b * kfac[key]], colors="w", linewidths=1.5)
                if kind == "maps":
                    a.contourf(X, Y, (~surf["feasible"]).astype(float), levels=[0.5, 1.5], colors="none",
                               hatches=["//"])
                a.plot(pts[:, 0], pts[:, 1], "k.", ms=3)
                (l0, h0), (l1, h1) = xint
                if np.isfinite([l0, h0, l1, h1]).all():
                    a.add_patch(plt.Rectangle((l0, l1), h0 - l0, h1 - l1, fill=False, ec="r", lw=1.2))
                a.plot(*xopt, marker="*", color="r", ms=13, mec="k")
                a.set_xlabel(f"{names[0]} [{unit[0]}]")
                a.set_ylabel(f"{names[1]} [{unit[1]}]")
                title = labels[key]
                a.set_title(title if kind == "maps" else f"half-width of {title}", fontsize=9)
            fig.tight_layout()
            figs[kind] = to_png(fig, dpi)
    elif len(names) == 1:
        x = surf["axes"][0]
        fig, axes = plt.subplots(1, ncol, figsize=(4.6 * ncol, 3.6), squeeze=False)
        for a, key in zip(axes[0], keys):
            a.plot(x, surf[key], "C0-", lw=1)
            est = np.array([p[key] for p in opt["points"]]) * kfac[key]
            hw = np.array([p[f"{key}_half_width"] for p in opt["points"]]) * kfac[key]
            a.errorbar(pts[:, 0], est, yerr=hw, fmt="k.", capsize=2)
            if key != "objective":
                c = r.problem.constraints[int(key.split("_")[1])]
                for b in (c.lower, c.upper):
                    if b is not None:
                        a.axhline(b * kfac[key], color="r", lw=0.8, ls="--")
            a.axvline(xopt[0], color="r")
            if np.isfinite(xint[0]).all():
                a.axvspan(*xint[0], color="r", alpha=0.15)
            a.set_xlabel(f"{names[0]} [{unit[0]}]")
            a.set_title(labels[key], fontsize=9)
        fig.tight_layout()
        figs["maps"] = to_png(fig, dpi)
    conv = [c for c in opt.get("convergence") or [] if "optimum" in c]
    if len(conv) >= 2:
        n = np.array([c["n_samples"] for c in conv], dtype=float)
        fig, axes = plt.subplots(1, len(names) + 1, figsize=(4.0 * (len(names) + 1), 3.4), squeeze=False)
        for a, k, f, u in zip(axes[0], names, fac, unit):
            v = np.array([c["optimum"][k] for c in conv], dtype=float) * f
            lo = np.array([c["optimum_interval"][k][0] for c in conv], dtype=float) * f
            hi = np.array([c["optimum_interval"][k][1] for c in conv], dtype=float) * f
            a.errorbar(n, v, yerr=np.clip(np.vstack([v - lo, hi - v]), 0, None), fmt="o-", capsize=3)
            a.set_xscale("log", base=2)
            a.set_xlabel("samples N (per design point)")
            a.set_title(f"optimum {k} [{u}]", fontsize=9)
        a = axes[0, -1]
        v = np.array([c["value"] for c in conv], dtype=float) * kfac["objective"]
        lo = np.array([c["value_interval"][0] for c in conv], dtype=float) * kfac["objective"]
        hi = np.array([c["value_interval"][1] for c in conv], dtype=float) * kfac["objective"]
        a.errorbar(n, v, yerr=np.clip(np.vstack([v - lo, hi - v]), 0, None), fmt="o-", color="C3", capsize=3)
        a.set_xscale("log", base=2)
        a.set_xlabel("samples N (per design point)")
        a.set_title(f"optimal {labels['objective']}", fontsize=9)
        fig.tight_layout()
        figs["convergence"] = to_png(fig, dpi)
    return figs


def optimisation_html(opt: Mapping[str, Any] | None, figs: Mapping[str, bytes | None]) -> str:
    """The section's HTML."""
    if not opt:
        return ("<p>No design variables in this store. A robust optimisation study declares "
                "<code>Study(design={...}, objective={...}, constraints=[...])</code> (docs/optimisation.md).</p>")
    if "result" not in opt:
        return f"<p class='warn'>The optimisation could not be solved: {_e(opt.get('error', ''))}</p>"
    r = shown(opt)
    names = opt["variables"]
    disp = opt.get("display") or {}

    def fk(k):
        return float((disp.get(k) or {}).get("factor", 1.0))

    lvl = f"{100 * r['level']:g} %"
    out = [f"<p class='verdict{' warn' if not r['feasible'] else ''}'>{_e(opt['verdict'])}</p>"]
    rows = [[_e(k), _num(r["optimum"][k]), f"[{_num(r['optimum_interval'][k][0])}, {_num(r['optimum_interval'][k][1])}]",
             _num((r["grid_optimum"] or {}).get(k)), _e(r["units"].get(k, ""))] for k in names]
    rows.append([_e(r["labels"]["objective"]), _num(r["value"]),
                 f"[{_num(r['value_interval'][0])}, {_num(r['value_interval'][1])}]", _num(r["grid_value"]),
                 _e(r["units"]["objective"])])
    out.append(_table(["", "optimum (refined)", f"{lvl} interval", "best grid point", "units"], rows))
    if r["constraints"]:
        out.append(_table(["constraint", "value at the optimum", f"{lvl} interval", "binding", "active"],
                          [[_e(c["label"]), _num(c["value"]), f"[{_num(c['interval'][0])}, {_num(c['interval'][1])}]",
                            "yes" if c["binding"] else "no", "yes" if c["active"] else "no"] for c in r["constraints"]]))
    loo = (r.get("surrogate") or {}).get("leave_one_out") or {}
    if loo:
        out.append("<p>Surrogate check, leave-one-out over the grid points (each left out, the surrogate refitted "
                   "on the others; pessimistic at the boundary):</p>" + _table(
            ["statistic", "rms error", "max |error|", "half-width at the optimum", "ratio"],
            [[_e(r["labels"].get(k, k)), _num(_x(v["rms_error"], fk(k)), 3), _num(_x(v["max_abs_error"], fk(k)), 3),
              _num(_x(v["half_width_at_optimum"], fk(k)), 3),
              f"<span class='{'warn' if isinstance(v['ratio'], float) and v['ratio'] > LOO_WARN else ''}'>"
              f"{_num(v['ratio'], 3)}</span>"] for k, v in loo.items()]))
    out.append(_img(figs.get("maps"), "maps of the objective and constraints"))
    out.append(_img(figs.get("half_widths"), "interval half-widths of the grid estimates"))
    conv = opt.get("convergence") or []
    if conv:
        out.append("<p>Convergence of the optimum with the number of samples N:</p>" + _table(
            ["N", *names, "value", "feasible"],
            [[f"{c['n_samples']:,}", *(f"{_num(_x(c['optimum'][k], fk(k)))} [{_num(_x(c['optimum_interval'][k][0], fk(k)))}, "
                                       f"{_num(_x(c['optimum_interval'][k][1], fk(k)))}]" if "optimum" in c else "–"
                                       for k in names),
              f"{_num(_x(c['value'], fk('objective')))} [{_num(_x(c['value_interval'][0], fk('objective')))}, "
              f"{_num(_x(c['value_interval'][1], fk('objective')))}]" if "value" in c
              else _e(c.get("error", "")), "yes" if c.get("feasible") else "no"] for c in conv]))
        out.append(_img(figs.get("convergence"), "convergence of the optimum"))
    fails = sum(p["n_failed"] for p in opt["points"])
    out.append(
        f"<p class='meta'>{opt['n_points']} design points ({' × '.join(map(str, opt['shape']))} grid over "
        f"{', '.join(names)}), {_samples(r, 'meta')} ({fails:,} failed rows, missing at "
        "their design point only). Estimates at the grid points, then surrogates "
        f"({_e(r['surrogate'].get('method'))}, kernel {_e(r['surrogate'].get('kernel'))}, degree "
        f"{_e(r['surrogate'].get('degree'))}, over the design scaled to [0, 1]) refined by "
        "scipy.optimize.minimize (SLSQP, multi-start). Interval: percentile bootstrap over the samples (a resample takes "
        "the same sample indices at every design point, which keeps the common random numbers), "
        f"{r['n_bootstrap']} resamples, {r['n_bootstrap_feasible']} with a feasible optimum. A constraint is binding "
        "when the refined optimum sits on its bound, active when binding or when its interval at the optimum contains "
        "the bound. The maps show the surrogates (feasible region unhatched; white lines: the bounds; dots: grid "
        "points; star: the optimum; red box: its interval). The interval does not include the surrogate's "
        "interpolation error between grid points (the leave-one-out table measures it): refine the grid when "
        "it is not small against the half-widths. "
        "The statistics in the other sections of this report are those of the design point nearest to the "
        "optimum. See docs/optimisation.md.</p>")
    return "".join(out)
