"""Robust optimisation of the rate of penetration over rotation speed and feed velocity.

    uqdrill run studies/robust_rop.py                 # -> results/robust_rop.zarr (the study below)
    uqdrill report results/robust_rop.zarr            # maps, optimum and its interval, convergence
    python studies/robust_rop.py                      # both bit-torque lengths, reports, docs/optimisation.md
    python studies/robust_rop.py --reduced            # the same, a reduced size (~10 min on 2 cores)

Design variables: the imposed rotation speed Omega in [45, 60] rpm and feed velocity V0 in
[10, 30] m/h (the ranges of the literature's efficiency map), on a 3 x 3 grid. Random inputs, the
same at every design point (common random numbers): the wall friction mu_FS ~ U(2.5e-4, 7.5e-4)
(+-50 % around ENOC 2014 Table 1), the bit-rock alpha_BR ~ Gamma (mean 180 s/m, CoV 10 %, the
maximum-entropy model of bit_rock_uncertainty.py) and mu_BR ~ U(0.03, 0.05).

Problem: maximise the robust ROP E[ROP] - std[ROP] subject to P(stick_slip_severity > 5) <= 0.2
and E[max_impact_speed] <= 1 m/s. Both constraints are on extremes over the window [13.45, 33.85] s
(an extreme grows with its window: the same thresholds are stricter than on a shorter window); the
store also holds their window-independent counterparts (bit_speed_cov, stick_fraction,
impact_speed_p90). The same store also answers other problems (the objective and constraints are
not part of its identity): `python studies/robust_rop.py` also maximises the mean axial efficiency
(the literature's output/input power ratio) under the same constraints, and runs the whole study
again with the bit-torque length l = 0.1 m (the paper's implicit 1 m against a bit-radius scale) to
show how the map and the optimum depend on it.

Size: 9 design points x 12 samples = 108 realisations (l = 1 m; 6 per point, 54, for l = 0.1 m), 100 elements (the convergence
study's mesh) over 33.85 s, quantities over [13.45, 33.85] s, the window the window check shows
settled (docs/time-averages.md); about 15 s of CPU per realisation (1880 s measured for 123 of
them; more at high feed and speed), about 14 min for l = 1 m and 7 min for l = 0.1 m on 2 idle
cores. More samples per point: `N_PER_POINT`. `--reduced`: 4 x 4 points x 24 (l = 1 m) and 16 (l = 0.1 m) samples, 24 elements
over 2 s (quantities over [1, 2] s), in stores of their own (`robust_rop_reduced*`): a quick
demonstration on a window the report flags as biased, not a result.
"""

from __future__ import annotations

import math

import chaospy

from uqdrill.physics.params import M_PER_H, RPM
from uqdrill.study import Study

DESIGN = {"omega": (45 * RPM, 60 * RPM), "v0": (10 * M_PER_H, 30 * M_PER_H)}
GRID = {"omega": 3, "v0": 3}
N_PER_POINT = 12
#: samples per design point of the l = 0.1 m study (its map is flatter: fewer samples suffice to show it)
N_PER_POINT_L01 = 6
#: the settled window of the window check (docs/time-averages.md): 13.45 s of spin-up, then 20.4 s;
#: 100 elements, the mesh of the convergence study
SIMULATION = {"n_elements": 100, "t_end": 33.85, "transient": 13.45}
OBJECTIVE = {"quantity": "rop", "statistic": "mean_minus_k_std", "k": 1.0, "sense": "max"}
CONSTRAINTS = [
    {"quantity": "stick_slip_severity", "statistic": "exceedance", "threshold": 5.0, "upper": 0.2},
    {"quantity": "max_impact_speed", "statistic": "mean", "upper": 1.0},
]
#: the literature's map: the mean axial efficiency, same constraints (answered from the same store)
EFFICIENCY_OBJECTIVE = {"quantity": "axial_efficiency", "statistic": "mean", "sense": "max"}
QOIS = ["rop", "stick_slip_severity", "max_impact_speed", "n_shocks", "efficiency", "axial_efficiency",
        "mean_weight_on_bit", "mean_torque_on_bit", "bit_speed_cov", "stick_fraction", "impact_speed_p90"]
REDUCED = {"grid": {"omega": 4, "v0": 4}, "n_per_point": {1.0: 24, 0.1: 16},
           "simulation": {"n_elements": 24, "t_end": 2.0, "transient": 1.0}}


def make_study(name: str = "robust_rop", *, grid=GRID, n_per_point: int = N_PER_POINT, simulation=SIMULATION,
               bit_torque_length: float = 1.0) -> Study:
    n_points = 1
    for m in grid.values():
        n_points *= m
    return Study(
        name=name,
        description=f"robust ROP over Omega in [45, 60] rpm and V0 in [10, 30] m/h, {n_per_point} common-random-"
                    f"numbers samples per design point, bit_torque_length {bit_torque_length:g} m",
        random={"mu_fs": chaospy.Uniform(2.5e-4, 7.5e-4), "alpha_br": chaospy.Gamma(100.0, scale=1.8),
                "mu_br": chaospy.Uniform(0.03, 0.05)},
        base={} if bit_torque_length == 1.0 else {"bit_torque_length": bit_torque_length},
        design=DESIGN, design_grid=dict(grid), objective=OBJECTIVE, constraints=CONSTRAINTS,
        qois=QOIS, n_samples=n_per_point * n_points, seed=2014, simulation=dict(simulation),
    )


study = make_study()


# ---------------------------------------------------------------- both lengths, reports, docs/optimisation.md
def _studies(reduced: bool) -> dict[float, Study]:
    if not reduced:
        return {1.0: study, 0.1: make_study("robust_rop_l01", n_per_point=N_PER_POINT_L01, bit_torque_length=0.1)}
    r = REDUCED
    return {l: make_study("robust_rop_reduced" + ("" if l == 1.0 else "_l01"), grid=r["grid"],
                          n_per_point=r["n_per_point"][l], simulation=r["simulation"], bit_torque_length=l)
            for l in (1.0, 0.1)}


def _fmt_point(d, names=("omega", "v0")) -> str:
    conv = {"omega": (1 / RPM, "rpm"), "v0": (1 / M_PER_H, "m/h")}
    return ", ".join(f"{k} = {d[k] * conv[k][0]:.1f} {conv[k][1]}" for k in names if d.get(k) is not None)


def _fmt_interval(lo_hi, k) -> str:
    f = 1 / RPM if k == "omega" else 1 / M_PER_H
    return f"[{lo_hi[0] * f:.1f}, {lo_hi[1] * f:.1f}]"


def _table(est, keys, labels, scale) -> list[str]:
    """A markdown table of grid estimates (rows omega, columns v0)."""
    om = sorted(set(np.round(est.omega.values / RPM, 6)))
    vv = sorted(set(np.round(est.v0.values / M_PER_H, 6)))
    lines = []
    for key in keys:
        lines += ["", f"{labels[key]} (± interval half-width), rows Omega [rpm], columns V0 [m/h]:", "",
                  "| Omega \\ V0 | " + " | ".join(f"{v:g}" for v in vv) + " |", "|---" * (len(vv) + 1) + "|"]
        for o in om:
            cells = []
            for v in vv:
                d = int(np.flatnonzero(np.isclose(est.omega.values / RPM, o) & np.isclose(est.v0.values / M_PER_H, v))[0])
                cells.append(f"{est[key].values[d] * scale[key]:.3g} ± {est[key + '_half_width'].values[d] * scale[key]:.2g}")
            lines.append(f"| {o:g} | " + " | ".join(cells) + " |")
    return lines


def _shape_of_map(est, l: float) -> str:
    """Where the mean axial efficiency of the grid grows, and the steady-drilling estimate beside it."""
    om = np.round(est.omega.values / RPM, 6)
    vv = np.round(est.v0.values / M_PER_H, 6)
    E = est.objective.values
    oms, vvs = sorted(set(om)), sorted(set(vv))
    M = np.array([[E[(om == o) & (vv == v)][0] for v in vvs] for o in oms])
    up_v = bool(np.all(np.diff(M, axis=1) > 0))
    down_o = bool(np.all(np.diff(M, axis=0) < 0))
    i, j = np.unravel_index(np.argmax(M), M.shape)
    interior = 0 < i < len(oms) - 1 and 0 < j < len(vvs) - 1

    def steady(o, v):  # V0 / (V0 + mu_BR xi(Omega) Omega l), mu_BR at its mean 0.04
        w = o * RPM
        xi = math.tanh(w) + 2 * w / (1 + w * w)
        return v * M_PER_H / (v * M_PER_H + 0.04 * xi * w * l)

    return (f"the grid map of E[axial_efficiency] {'increases with V0 at every Omega' if up_v else 'is not monotone in V0'} "
            f"and {'decreases with Omega at every V0' if down_o else 'is not monotone in Omega'}; its largest grid value "
            f"{100 * M[i, j]:.2f} % is at Omega = {oms[i]:g} rpm, V0 = {vvs[j]:g} m/h ({'interior' if interior else 'on the boundary'}). "
            f"Steady-drilling estimate V0 / (V0 + mu_BR xi(Omega) Omega l) at the corners (45, 10), (45, 30), (60, 10), "
            f"(60, 30): {', '.join(f'{100 * steady(o, v):.2f} %' for o, v in ((45, 10), (45, 30), (60, 10), (60, 30)))}; "
            f"measured there: {100 * M[0, 0]:.2f} %, {100 * M[0, -1]:.2f} %, {100 * M[-1, 0]:.2f} %, {100 * M[-1, -1]:.2f} %.")


def main(argv=None) -> None:
    import argparse
    import json
    import subprocess
    import time
    from pathlib import Path

    from uqdrill.provenance import machine, update_markdown_section
    from uqdrill.report import build_report
    from uqdrill.report.optimisation import optimisation_figures, optimisation_summary
    from uqdrill.stats import open_store
    from uqdrill.stats.optimisation import Problem, design_estimates, optimise
    from uqdrill.study import run

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reduced", action="store_true", help="the reduced size (docs run)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-run", action="store_true", help="only the reports and the docs, from existing stores")
    args = ap.parse_args(argv)
    root = Path(__file__).resolve().parents[1]
    studies = _studies(args.reduced)
    seconds, started, wall = {}, {}, {}
    for l, s in studies.items():
        path = root / "results" / f"{s.name}.zarr"
        if not args.no_run:
            run(s, store=path, workers=args.workers, resume=path.exists(), progress="log", echo=print)
        build_report(path, n_resamples=199)
        ds_ = open_store(path)
        runs = json.loads(ds_.attrs.get("runs", "[]"))
        wall[l] = float(np.nanmean(np.asarray(ds_.wall_time.values, dtype=float)))
        seconds[l] = sum(r.get("seconds") or 0 for r in runs)
        started[l] = runs[0]["started"] if runs else "?"
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, check=True).stdout.strip()
    except Exception:  # pragma: no cover
        commit = "?"
    figdir = root / "docs" / "figures"
    figdir.mkdir(parents=True, exist_ok=True)
    tag = "robust_rop_reduced" if args.reduced else "robust_rop"
    lines = []
    s1 = studies[1.0]
    lay = s1.design_layout()
    sim = s1.simulation
    lines += [
        f"Run of `python studies/robust_rop.py{' --reduced' if args.reduced else ''}` (stores started "
        + ", ".join(f"{started[l]} (l = {l:g} m)" for l in started)
        + f"; this section written at commit {commit}, {time.strftime('%Y-%m-%d')}), {machine()}, {args.workers} worker "
        "processes on a machine shared with other jobs (wall times are upper bounds).",
        "",
        ("**Reduced size, not the shipped one**: " if args.reduced else "") +
        f"{' x '.join(map(str, lay.shape))} design grid over (Omega, V0), "
        + ", ".join(f"{s.n_samples // s.n_design} samples per point for l = {l:g} m ({s.n_samples} realisations)"
                    for l, s in studies.items())
        + f"; {sim['n_elements']} elements over {sim['t_end']:g} s, quantities over [{sim['transient']:g}, "
        f"{sim['t_end']:g}] s. Driver time (the stores' run records): "
        + ", ".join(f"{seconds[l] / 60:.1f} min (l = {l:g} m)" for l in seconds)
        + "; mean model time per realisation " + ", ".join(f"{wall[l]:.2f} s (l = {l:g} m)" for l in wall)
        + (". With so few samples the intervals below are wide: they are the honest Monte Carlo uncertainty of this "
           "run, not of the method." if args.reduced else "."),
    ]
    eff_rows = []
    for l, s in studies.items():
        path = root / "results" / f"{s.name}.zarr"
        ds = open_store(path)
        opt = optimisation_summary(ds, n_bootstrap=200, convergence_bootstrap=50)
        figs = optimisation_figures(opt, dpi=70)
        for k, png in figs.items():
            (figdir / f"{tag}_l{str(l).replace('.', '')}_{k}.png").write_bytes(png)
        r = opt["result"]
        acc_failed = sum(p["n_failed"] for p in opt["points"])
        lines += ["", f"### Bit-torque length l = {l:g} m ({s.name})", "",
                  f"Report: `uqdrill report results/{s.name}.zarr`. Failed realisations: {acc_failed}.", "",
                  f"* Problem: maximise {opt['labels']['objective']} subject to "
                  + "; ".join(c["label"] for c in r["constraints"]) + ".",
                  f"* Optimum: {_fmt_point(r['optimum'])} (95 % intervals: Omega "
                  f"{_fmt_interval(r['optimum_interval']['omega'], 'omega')} rpm, V0 "
                  f"{_fmt_interval(r['optimum_interval']['v0'], 'v0')} m/h); robust ROP "
                  f"{r['value'] * 3600:.2f} m/h [{r['value_interval'][0] * 3600:.2f}, {r['value_interval'][1] * 3600:.2f}]"
                  f"; feasible: {'yes' if r['feasible'] else 'NO'}; active constraints: "
                  + (", ".join(c["label"] for c in r["constraints"] if c["active"]) or "none") + ".",
                  f"* Best grid point: {_fmt_point(r['grid_optimum'] or {})}.",
                  "* Constraints at the optimum: " + "; ".join(
                      f"{c['label']}: {c['value']:.3g} [{c['interval'][0]:.3g}, {c['interval'][1]:.3g}]"
                      for c in r["constraints"]) + ".",
                  "* Surrogate check (leave-one-out rms error / half-width of the interval at the optimum): " + ", ".join(
                      f"{opt['labels'].get(k, k)}: {v['ratio']:.2f}" for k, v in r["surrogate"]["leave_one_out"].items()
                      if v.get("ratio") is not None and np.isfinite(v["ratio"])) + " (above 0.5: the interpolation between grid points matters; a finer grid or more samples).",
                  "", f"![maps, l = {l:g} m](figures/{tag}_l{str(l).replace('.', '')}_maps.png)", "",
                  f"![half-widths, l = {l:g} m](figures/{tag}_l{str(l).replace('.', '')}_half_widths.png)", ""]
        if "convergence" in figs:
            lines += [f"![convergence, l = {l:g} m](figures/{tag}_l{str(l).replace('.', '')}_convergence.png)", ""]
        conv = [c for c in opt["convergence"] if "optimum" in c]
        if conv:
            lines += ["Convergence of the optimum with N (samples per design point): " + "; ".join(
                f"N = {c['n_samples']}: {_fmt_point(c['optimum'])}, robust ROP {c['value'] * 3600:.2f} m/h"
                for c in conv) + "."]
        prob_eff = Problem.from_spec(EFFICIENCY_OBJECTIVE, CONSTRAINTS)
        est = design_estimates(ds, prob_eff, n_bootstrap=200)
        labels = {"objective": "E[axial_efficiency] [%]", "constraint_0": "P(stick_slip_severity > 5)",
                  "constraint_1": "E[max_impact_speed] [m/s]"}
        lines += _table(est, ["objective", "constraint_0"], labels,
                        {"objective": 100.0, "constraint_0": 1.0, "constraint_1": 1.0})
        est_rop = design_estimates(ds, Problem.from_spec({"quantity": "rop", "statistic": "mean"}), n_bootstrap=200)
        lines += _table(est_rop, ["objective"], {"objective": "E[ROP] [m/h]"}, {"objective": 3600.0})
        eo = optimise(ds, prob_eff, n_bootstrap=200).as_dict()
        eo["shape"] = _shape_of_map(est, l)
        eff_rows.append((l, eo))
    lines += ["", "### The efficiency map against the literature", "",
              "Maximising the mean axial efficiency (the output/input power ratio of the literature) under the same "
              "constraints, from the same stores:", ""]
    for l, eo in eff_rows:
        lines.append(f"* l = {l:g} m: {eo['shape']}")
    for l, eo in eff_rows:
        lines.append(f"* l = {l:g} m: optimum {_fmt_point(eo['optimum'])} (Omega "
                     f"{_fmt_interval(eo['optimum_interval']['omega'], 'omega')} rpm, V0 "
                     f"{_fmt_interval(eo['optimum_interval']['v0'], 'v0')} m/h), E[axial_efficiency] = "
                     f"{100 * eo['value']:.2f} % [{100 * eo['value_interval'][0]:.2f}, {100 * eo['value_interval'][1]:.2f}]"
                     f"; feasible: {'yes' if eo['feasible'] else 'NO'}.")
    (root / "results" / f"{tag}_efficiency.json").write_text(json.dumps({str(l): eo for l, eo in eff_rows}, indent=1))
    update_markdown_section(root / "docs" / "optimisation.md", "Results of studies/robust_rop.py", "\n".join(lines))
    write_noise_section(root, studies)
    print(f"wrote docs/optimisation.md and docs/figures/{tag}_*.png")


def write_noise_section(root, studies) -> None:
    """docs/optimisation.md, "Trajectory noise at the design points": the window check of the l = 1 m
    study (`uqdrill window studies/robust_rop.py`) against the spread across the random inputs at
    each design point (uqdrill.report.noise, grouped by design point)."""
    import json

    from uqdrill.provenance import update_markdown_section
    from uqdrill.report.noise import check_noise_rel_sd, noise_shares
    from uqdrill.report.window import default_check_path
    from uqdrill.stats import open_store

    s = studies[1.0]
    path = root / "results" / f"{s.name}.zarr"
    check_path = default_check_path(path)
    if not check_path.is_file():
        return
    check = json.loads(check_path.read_text())
    ds = open_store(path)
    shares = noise_shares(ds, path, check=check, group="design_point")
    pts = "; ".join(f"{p['label']}: " + ", ".join(f"{k} = {v:.4g}" for k, v in p["values"].items())
                    for p in check["points"])
    st = check["settings"]
    lines = [f"Window check `uqdrill window studies/robust_rop.py --t-end {st['t_end']:g} --twins {st['twins']} "
             f"--samples 1` ({st['date'][:10]}; points, SI units: {pts}); its verdict on the study's window:", ""]
    for r in check["quantities"]:
        w = r["windows"][0]
        lines.append(f"* {r['quantity']}: bias {100 * w['rel_bias']:+.2f} % [{100 * w['rel_low']:+.2f}, "
                     f"{100 * w['rel_high']:+.2f}] against [{r['long_window'][0]:.3g}, {r['long_window'][1]:g}] s "
                     f"(tolerance {100 * w['tolerance']:g} %){': **fails**' if w['fails'] else ''}")
    names = sorted({q for q, _ in shares})
    lines += ["", "Trajectory-noise share of the spread across the random inputs, per design point (the check's "
              "twin noise scaled to the study's window, over the variance of the quantity at the point; the "
              "inputs explain at most 1 - share), minimum / median / maximum over the "
              f"{len({g for _, g in shares})} points:", "",
              "| quantity | trajectory noise of one realisation (at the check's points) | CoV across the inputs (median over the points) | "
              "noise share: min / median / max |", "|---|---|---|---|"]
    for q in names:
        sh = np.array([r["share"] for (k, _), r in shares.items() if k == q])
        cv = np.array([r["cov"] for (k, _), r in shares.items() if k == q])
        c = next(r for r in check["quantities"] if r["quantity"] == q)  # the noise at the check's points
        nz = check_noise_rel_sd(c, s.simulation["t_end"] - s.simulation["transient"])
        lines.append(f"| {q} | {100 * nz:.2f} % | {100 * np.median(cv):.2f} % | {100 * sh.min():.0f} % / "
                     f"{100 * np.median(sh):.0f} % / {100 * sh.max():.0f} % |")
    update_markdown_section(root / "docs" / "optimisation.md", "Trajectory noise at the design points",
                            "\n".join(lines))


import numpy as np  # noqa: E402  (used by the docs writer only)

if __name__ == "__main__":
    main()
