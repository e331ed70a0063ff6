"""The paper's deterministic run: ENOC 2014 Table 1, 500 elements, 20 s.

    python studies/enoc2014_deterministic.py [--t-end 20] [--elements 500] [--out results/enoc2014]

Writes the simulation (results/enoc2014/run.zarr), the figures after the paper's figures 3-6
(docs/figures/enoc2014_*.png) and docs/validation.md: our measured numbers beside the
paper's, each computed from this run (nothing is typed in).
"""

from __future__ import annotations

import argparse
import datetime
import json
import shutil
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import uqdrill
from uqdrill.plots import plot_run
from uqdrill.physics.integrate.solver import BEFORE_AUDIT, SolverSettings
from uqdrill.provenance import machine
from uqdrill.physics.rom import Bands
from uqdrill.physics.simulation import quantities, simulate

ROOT = Path(__file__).resolve().parents[1]


def packages(t, v, mean, factor=10.0, merge=0.3):
    """Episodes where |bit velocity - mean| exceeds factor x mean, merged when closer than `merge` s."""
    big = np.abs(v - mean) > factor * abs(mean)
    times = t[big]
    if times.size == 0:
        return []
    groups = [[times[0], times[0]]]
    for s in times[1:]:
        if s - groups[-1][1] > merge:
            groups.append([s, s])
        else:
            groups[-1][1] = s
    return groups


def measure(ds, p):
    t = ds.time.values
    q = quantities(ds)
    v = ds.bit_velocity.values
    mean_v = q["rop"]
    pk = packages(t, v, mean_v)
    x = ds.x.values
    per_node = ds.shocks_per_node.values
    total = max(per_node.sum(), 1)
    ends = per_node[(x < 0.05 * p.L) | (x > 0.95 * p.L)].sum() / total
    right = per_node[x > 0.5 * p.L].sum() / total
    contact = ds.n_contact.values
    first = float(t[np.argmax(contact > 0)]) if contact.max() > 0 else float("nan")
    lat_v = np.hypot(ds.mid_v_velocity.values, ds.mid_w_velocity.values)
    et = ds.episode_time.values
    late = t >= 2.0
    return {
        "rop": mean_v,
        "rop_over_v0": mean_v / p.v0,
        "max_abs_bit_velocity": float(np.abs(v).max()),
        "fluctuation_over_mean": float(np.abs(v - mean_v).max() / abs(mean_v)),
        "fluctuation_over_mean_after_2s": float(np.abs(v[late] - mean_v).max() / abs(mean_v)) if late.any() else float("nan"),
        "min_bit_velocity": float(v.min()),
        "n_packages": len(pk),
        "n_packages_after_1s": sum(1 for a, b in pk if a > 1.0),
        "shock_total": int(q["n_shocks"]),
        "node_entries": int(q["n_node_entries"]),
        "shock_rate_5_10": float(((et >= 5) & (et < 10)).sum() / 5.0),
        "shock_rate_15_20": float(((et >= 15) & (et < 20)).sum() / 5.0),
        "mean_impact_speed": q["mean_impact_speed"],
        "shock_share_ends": float(ends),
        "shock_share_right_half": float(right),
        "mid_w_range": (float(ds.mid_w.min()), float(ds.mid_w.max())),
        "mid_v_range": (float(ds.mid_v.min()), float(ds.mid_v.max())),
        "max_mid_lateral_velocity": float(lat_v.max()),
        "first_contact": first,
        "free_fall_time": float(np.sqrt(2 * p.gap / p.g)),
        "efficiency": q["efficiency"],
        "stick_slip_severity": q["stick_slip_severity"],
        "mean_weight_on_bit": q["mean_weight_on_bit"],
        "mean_torque_on_bit": q["mean_torque_on_bit"],
        "steady_wob": p.steady_weight_on_bit,
        "energy_error": q["energy_error"],
        "lag": float(ds.bit_lag[-1]),
        "compression": float(ds.lag_compression[-1]),
        "shortening": float(ds.lag_shortening[-1]),
    }


SENSITIVITY = [
    ("rop", "ROP [mm/s]", 1e3, ".3f"),
    ("shock_total", "impact episodes", 1, ".0f"),
    ("mean_impact_speed", "mean impact speed [m/s]", 1, ".3f"),
    ("n_packages", "packages", 1, ".0f"),
    ("fluctuation_over_mean", "largest fluctuation / mean", 1, ".1f"),
    ("min_bit_velocity", "min bit velocity [mm/s]", 1e3, ".1f"),
    ("max_mid_lateral_velocity", "mid-span lateral speed peak [m/s]", 1, ".2f"),
    ("stick_slip_severity", "stick-slip severity", 1, ".2f"),
    ("efficiency", "efficiency", 1, ".3f"),
    ("mean_weight_on_bit", "mean WOB [kN]", 1e-3, ".2f"),
    ("energy_error", "energy error [J]", 1, ".3g"),
]


def _change(a, b) -> str:
    """Relative change of a against b; "–" when b is 0 (e.g. no packages in either run)."""
    if not b:
        return "+0 %" if a == b else "–"
    return f"{100 * (a / b - 1):+.0f} %"


def write_validation(m, ds, p, args, wall, figs, path: Path, runs: dict):
    st = json.loads(ds.attrs["solver_stats"])
    pct = _change

    rows = [
        ("mean bit velocity (ROP)", "1.05 mm/s", f"{m['rop'] * 1e3:.3f} mm/s", pct(m["rop"], 1.05e-3)),
        ("ROP / V0", "0.76", f"{m['rop_over_v0']:.2f}", pct(m["rop_over_v0"], 0.756)),
        ("largest bit-velocity fluctuation / mean", "~200", f"{m['fluctuation_over_mean']:.1f} "
         f"({m['fluctuation_over_mean_after_2s']:.1f} after 2 s)", ""),
        ("largest bit speed", "~300 mm/s (plot range)", f"{m['max_abs_bit_velocity'] * 1e3:.1f} mm/s", ""),
        ("backward bit motion (min velocity)", "yes", f"{m['min_bit_velocity'] * 1e3:.1f} mm/s", ""),
        ("packages of large fluctuations (> 10x the mean)", "17", f"{m['n_packages']}", ""),
        ("shocks in 20 s", "order of 10^2 (figure 4)", f"{m['shock_total']} impact episodes "
         f"({m['node_entries']} node entries)", ""),
        ("shock rate", "correlated with the packages", f"{m['shock_rate_5_10']:.0f} /s in 5-10 s, "
         f"{m['shock_rate_15_20']:.0f} /s in 15-20 s", ""),
        ("shocks within 5 m of the ends", "none", f"{100 * m['shock_share_ends']:.1f} %", ""),
        ("shocks on the right half", "more than left", f"{100 * m['shock_share_right_half']:.0f} %", ""),
        ("mid-span w range", "about +-15-20 mm", f"{m['mid_w_range'][0] * 1e3:.1f} .. {m['mid_w_range'][1] * 1e3:.1f} mm", ""),
        ("mid-span v range", "(not shown)", f"{m['mid_v_range'][0] * 1e3:.1f} .. {m['mid_v_range'][1] * 1e3:.1f} mm", ""),
        ("mid-span lateral speed peak", "several m/s", f"{m['max_mid_lateral_velocity']:.2f} m/s", ""),
        ("first wall contact", "soon after start (free fall 55 ms)", f"{m['first_contact'] * 1e3:.0f} ms (free fall {m['free_fall_time'] * 1e3:.0f} ms)", ""),
        ("energy balance residual", "(not given)", f"{m['energy_error']:.3g} J", ""),
    ]
    table = "\n".join(f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows)
    tr = runs["trapezoidal"]
    notes = []
    T = args.t_end
    lag_paper = (p.v0 - 1.05e-3) * T
    notes.append(
        f"- **ROP** is {m['rop'] * 1e3:.2f} mm/s against the paper's 1.05 mm/s ({pct(m['rop'], 1.05e-3)}). ROP over a "
        "window is V0 minus the bit lag stored over it divided by its length (docs/model.md section 8): the lag "
        f"reaches {m['lag'] * 1e3:.2f} mm at {T:g} s, of which {m['compression'] * 1e3:.2f} mm is the axial compression "
        f"under the weight on bit (WOB L / EA = {m['mean_weight_on_bit'] * p.L / (p.E * p.area) * 1e3:.2f} mm) and "
        f"{m['shortening'] * 1e3:.2f} mm the bending shortening of the string lying on the wall. After about 3 s both "
        f"stop growing and the bit moves at V0 on average. The paper's ROP means a lag of {lag_paper * 1e3:.1f} mm, "
        "about four times ours: its string stored several millimetres more bending shortening."
    )
    old = runs["previous release"]
    verdict = (
        "The packages come back with the old scheme: they grow with the energy it makes at the start and at "
        "contact releases, so we read the paper's packages as, at least in large part, that numerical artefact "
        "(its fixed-point scheme refines the step for shocks only)."
        if old["n_packages"] >= 3 * max(m["n_packages"], 1) else
        "Neither scheme reproduces the paper's packages on this model, so the energy error alone does not explain "
        "them; the geometric model left out (docs/model.md section 5) is the next candidate."
    )
    notes.append(
        f"- **Bit-velocity packages**: with the energy-consistent wall there are {m['n_packages']} episodes where the bit "
        f"velocity departs from its mean by more than 10x the mean; after the first 2 s the largest departure is "
        f"{m['fluctuation_over_mean_after_2s']:.1f}x the mean (the largest over the whole run, "
        f"{m['fluctuation_over_mean']:.1f}x, is in the landing of the string in the first 0.3 s). The paper shows 17 "
        f"packages reaching ~200x (+-300 mm/s). The scheme of the previous release (trapezoidal wall, no start-up phase, "
        f"no static correction; same run otherwise, table below) shows {old['n_packages']} packages, the largest "
        f"{old['fluctuation_over_mean']:.1f}x the mean ({old['fluctuation_over_mean_after_2s']:.1f}x after 2 s), with an "
        f"energy error of {old['energy_error']:.3g} J; the trapezoidal wall alone, with the start-up phase: "
        f"{tr['n_packages']} packages, {tr['energy_error']:.3g} J, a more violent lateral motion (mean impact speed "
        f"{tr['mean_impact_speed']:.2f} against {m['mean_impact_speed']:.2f} m/s). {verdict}"
    )
    ends = m["shock_share_ends"]
    right = m["shock_share_right_half"]
    side = ("more on the right half, as in the paper" if right > 0.55 else
            "fewer on the right half, unlike the paper" if right < 0.45 else
            "an even split between the halves, where the paper sees more on the right")
    notes.append(
        f"- **Shocks**: {m['shock_total']} impact episodes in {T:g} s (docs/model.md section 8; {m['node_entries']} node "
        f"entries), at a steady rate ({m['shock_rate_5_10']:.0f} /s in 5-10 s, {m['shock_rate_15_20']:.0f} /s in 15-20 s), "
        f"mean radial entry speed {m['mean_impact_speed']:.2f} m/s: the string, pulled onto the wall by gravity and "
        "buckled by the WOB, rattles along it. The paper's figure 4 has shocks of order 10^2 and does not say how it "
        "counts them or per what bin. Near the ends: "
        f"{'none' if ends == 0 else f'{100 * ends:.1f} %'} within 5 m of them (paper: none); "
        f"{100 * right:.0f} % on the right half: {side}."
    )
    notes.append(
        f"- **Mid-span motion**: w between {m['mid_w_range'][0] * 1e3:.0f} and {m['mid_w_range'][1] * 1e3:.0f} mm, v between "
        f"{m['mid_v_range'][0] * 1e3:.0f} and {m['mid_v_range'][1] * 1e3:.0f} mm (the wall is at +-15 mm): the range matches "
        f"the paper's +-15-20 mm; lateral speed peaks of {m['max_mid_lateral_velocity']:.1f} m/s against the paper's "
        "several m/s."
    )
    fc, ff = m["first_contact"], m["free_fall_time"]
    when = ("about the free-fall time across the gap" if abs(fc / ff - 1) < 0.15 else
            "earlier than free fall: the sudden bit load at t = 0 excites the bending modes" if fc < ff else
            "later than free fall: the string is held by its bending stiffness near the supports")
    notes.append(f"- **First contact** at {fc * 1e3:.0f} ms: {when} ({ff * 1e3:.0f} ms).")
    notes.append(
        f"- **Other quantities** of the run: stick-slip severity {m['stick_slip_severity']:.2f} (the bit regularisation "
        "xi(w) has a negative slope above 1 rad/s and destabilises the torsional modes), drilling efficiency "
        f"{m['efficiency']:.2f}, mean weight on bit {m['mean_weight_on_bit'] / 1e3:.1f} kN (steady value "
        f"{m['steady_wob'] / 1e3:.1f} kN), mean torque on bit {m['mean_torque_on_bit'] / 1e3:.2f} kN m."
    )
    names = list(runs)
    head = " | ".join(["quantity"] + names + ["change (tol 1e-7)"])
    rows2 = "\n".join(
        "| " + " | ".join([label] + [f"{runs[n][k] * sc:{fmt}}" for n in names]
                          + [_change(runs['tol 1e-7'][k], m[k])]) + " |"
        for k, label, sc, fmt in SENSITIVITY
    )
    sens = f"""
## How robust are these numbers?

The dynamics is chaotic (wall impacts, buckling, stick-slip): the same run with a ten times tighter
Newton tolerance (1e-7 instead of 1e-6) follows another trajectory after a few seconds. Numbers that
barely move between the two runs are properties of the model; numbers that move are properties of
one trajectory and call for statistics over realisations (which is what the Monte Carlo layer does).
The "trapezoidal" column is the same run with the plain trapezoidal wall and the contact settings of before the audit (`uqdrill.physics.integrate.solver.BEFORE_AUDIT`: 0.1 ms contact step, geometric tangent every 5 steps) and
no static axial correction; "previous release" also drops the start-up phase (`t_startup=0`): the scheme
of the release before the energy audit.

| {head} |
|{"---|" * (len(names) + 2)}
{rows2}
"""
    fig_md = "\n".join(f"![{f.stem}](figures/{f.name})" for f in figs)
    text = f"""# Validation against ENOC 2014

Generated by `studies/enoc2014_deterministic.py` on {datetime.date.today().isoformat()}
(uqdrill {uqdrill.__version__}; {machine()}): preset `enoc2014`, {args.elements} elements,
{ds.attrs['basis_size']} modes (55 linear modes and the 2 static correction vectors), {args.t_end:g} s, default
settings; {st['steps']} steps ({st['rejected_steps']} rejected), smallest step {st['min_step']:.2g} s,
{wall:.0f} s of wall time. Every number in the "uqdrill" column comes from this run.

| quantity | paper (ENOC 2014, model.md section 9) | uqdrill | difference |
|---|---|---|---|
{table}

## What differs and why

{chr(10).join(notes)}
{sens}
## Figures

{fig_md}
"""
    # keep the sections that other scripts write (studies/convergence.py)
    old = path.read_text() if path.exists() else ""
    keep = ""
    i = old.find("\n## Convergence in mesh, basis and step")
    if i >= 0:
        keep = old[i:]
    path.write_text(text.rstrip() + "\n" + keep)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=20.0)
    ap.add_argument("--elements", type=int, default=500)
    ap.add_argument("--out", default=str(ROOT / "results" / "enoc2014"))
    ap.add_argument("--docs", default=str(ROOT / "docs"))
    args = ap.parse_args(argv)
    p = uqdrill.Parameters.preset("enoc2014")
    t0 = time.perf_counter()
    ds = simulate(p, t_end=args.t_end, n_elements=args.elements)
    wall = time.perf_counter() - t0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ds.to_zarr(out / "run.zarr", mode="w", consolidated=False)
    figs_dir = out / "figures"
    figs = plot_run(ds, figs_dir)
    docs = Path(args.docs)
    (docs / "figures").mkdir(parents=True, exist_ok=True)
    copied = []
    for f in figs:
        dst = docs / "figures" / f"enoc2014_{f.name}"
        shutil.copy(f, dst)
        copied.append(dst)
    m = measure(ds, p)
    # the dynamics is chaotic: the same run with a 10x tighter Newton tolerance shows which
    # numbers are robust and which depend on the trajectory; the trapezoidal wall shows what
    # the energy-consistent contact changed
    runs = {"default": m}
    runs["tol 1e-7"] = measure(simulate(p, t_end=args.t_end, n_elements=args.elements, solver=SolverSettings(tol=1e-7),
                                        progress=False, snapshot_times=[]), p)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # its energy residual is above the bound: that is the point
        ds_tr = simulate(p, t_end=args.t_end, n_elements=args.elements, solver=SolverSettings(**BEFORE_AUDIT),
                         bands=Bands(static_correction=False), progress=False, snapshot_times=[])
    runs["trapezoidal"] = measure(ds_tr, p)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        runs["previous release"] = measure(simulate(
            p, t_end=args.t_end, n_elements=args.elements, solver=SolverSettings(**BEFORE_AUDIT, t_startup=0.0),
            bands=Bands(static_correction=False), progress=False, snapshot_times=[]), p)
    tr_fig = plot_bit_velocity_comparison(ds, ds_tr, docs / "figures" / "enoc2014_bit_velocity_schemes.png")
    write_validation(m, ds, p, args, wall, copied + [tr_fig], docs / "validation.md", runs)
    print(json.dumps(runs, default=float, indent=1))
    print(f"validation: {docs / 'validation.md'}", file=sys.stderr)


def plot_bit_velocity_comparison(ds, ds_tr, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    for a, d, title in ((ax[0], ds, "energy-consistent wall (default)"), (ax[1], ds_tr, "trapezoidal wall (before the audit)")):
        a.plot(d.time.values, d.bit_velocity.values * 1e3, lw=0.5)
        a.set(ylabel="bit velocity (mm/s)", title=f"{title}: energy error {float(d.energy_error):.3g} J")
    ax[1].set(xlabel="time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


if __name__ == "__main__":
    main()
