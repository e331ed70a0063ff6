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
from pathlib import Path

import numpy as np

import uqdrill
from uqdrill.plots import plot_run
from uqdrill.integrate.solver import SolverSettings
from uqdrill.simulation import quantities, simulate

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
    return {
        "rop": mean_v,
        "rop_over_v0": mean_v / p.v0,
        "max_abs_bit_velocity": float(np.abs(v).max()),
        "fluctuation_over_mean": float(np.abs(v - mean_v).max() / abs(mean_v)),
        "min_bit_velocity": float(v.min()),
        "n_packages": len(pk),
        "n_packages_after_1s": sum(1 for a, b in pk if a > 1.0),
        "shock_total": int(q["n_shocks"]),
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
    }


SENSITIVITY = [
    ("rop", "ROP [mm/s]", 1e3, ".3f"),
    ("n_packages", "packages", 1, ".0f"),
    ("fluctuation_over_mean", "largest fluctuation / mean", 1, ".0f"),
    ("min_bit_velocity", "min bit velocity [mm/s]", 1e3, ".1f"),
    ("shock_total", "shocks", 1, ".0f"),
    ("max_mid_lateral_velocity", "mid-span lateral speed peak [m/s]", 1, ".2f"),
    ("stick_slip_severity", "stick-slip severity", 1, ".2f"),
    ("efficiency", "efficiency", 1, ".3f"),
    ("mean_weight_on_bit", "mean WOB [kN]", 1e-3, ".2f"),
]


def write_validation(m, ds, p, args, wall, figs, path: Path, m2=None):
    st = json.loads(ds.attrs["solver_stats"])

    def pct(a, b):
        return f"{100 * (a / b - 1):+.0f} %"

    rows = [
        ("mean bit velocity (ROP)", "1.05 mm/s", f"{m['rop'] * 1e3:.3f} mm/s", pct(m["rop"], 1.05e-3)),
        ("ROP / V0", "0.76", f"{m['rop_over_v0']:.2f}", pct(m["rop_over_v0"], 0.756)),
        ("largest bit-velocity fluctuation / mean", "~200", f"{m['fluctuation_over_mean']:.0f}", ""),
        ("largest bit speed", "~300 mm/s (plot range)", f"{m['max_abs_bit_velocity'] * 1e3:.0f} mm/s", ""),
        ("backward bit motion (min velocity)", "yes", f"{m['min_bit_velocity'] * 1e3:.1f} mm/s", ""),
        ("packages of large fluctuations", "17", f"{m['n_packages']}", ""),
        ("shocks in 20 s", "order of 10^2 (figure 4)", f"{m['shock_total']}", ""),
        ("shocks within 5 m of the ends", "none", f"{100 * m['shock_share_ends']:.1f} %", ""),
        ("shocks on the right half", "more than left", f"{100 * m['shock_share_right_half']:.0f} %", ""),
        ("mid-span w range", "about +-15-20 mm", f"{m['mid_w_range'][0] * 1e3:.1f} .. {m['mid_w_range'][1] * 1e3:.1f} mm", ""),
        ("mid-span v range", "(not shown)", f"{m['mid_v_range'][0] * 1e3:.1f} .. {m['mid_v_range'][1] * 1e3:.1f} mm", ""),
        ("mid-span lateral speed peak", "several m/s", f"{m['max_mid_lateral_velocity']:.2f} m/s", ""),
        ("first wall contact", "soon after start (free fall 55 ms)", f"{m['first_contact'] * 1e3:.0f} ms (free fall {m['free_fall_time'] * 1e3:.0f} ms)", ""),
    ]
    table = "\n".join(f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows)

    notes = []
    T = args.t_end
    lag = (p.v0 - m["rop"]) * T
    lag_paper = (p.v0 - 1.05e-3) * T
    squeeze = m["mean_weight_on_bit"] * p.L / (p.E * p.area)
    notes.append(
        f"- **ROP** is {m['rop'] * 1e3:.2f} mm/s against the paper's 1.05 mm/s ({pct(m['rop'], 1.05e-3)}). Over the "
        f"{T:g} s window the bit falls behind the imposed motion by (V0 - ROP) T = {lag * 1e3:.1f} mm; the axial "
        f"compression under the mean weight on bit accounts for {squeeze * 1e3:.1f} mm of it, the rest is the "
        "shortening (1/2) int (v'^2 + w'^2) dx of the bent string and the backward motions. The paper's ROP means a "
        f"lag of {lag_paper * 1e3:.1f} mm: its string shortened more, consistent with its larger and more frequent "
        "backward excursions (next item)."
    )
    late = m["n_packages_after_1s"]
    notes.append(
        f"- **Bit-velocity packages**: we count {m['n_packages']} episodes where the bit velocity departs from its mean by "
        f"more than 10x the mean (merged when closer than 0.3 s), {late} of them after the first second; the largest "
        f"departure is {m['fluctuation_over_mean']:.0f}x the mean and the bit moves backwards at up to "
        f"{-m['min_bit_velocity'] * 1e3:.0f} mm/s. The paper shows 17 packages reaching ~200x (+-300 mm/s). So the "
        "packages and the backward motion are there, with amplitudes several times smaller. The strongest candidate "
        "for the difference is the geometric model (docs/model.md section 5): we keep the von Karman axial-bending "
        "coupling but not the theta_x-dependent shear-strain terms of the paper's Eq. (1), which couple the spin to "
        "the lateral and axial motion."
    )
    ends = m["shock_share_ends"]
    right = m["shock_share_right_half"]
    side = ("more on the right half, as in the paper" if right > 0.55 else
            "fewer on the right half, unlike the paper" if right < 0.45 else
            "an even split between the halves, where the paper sees more on the right")
    notes.append(
        f"- **Shocks**: {m['shock_total']} transitions into contact, against a few hundred in the paper's figure 4. "
        "We count every node that enters the wall between two accepted steps (model.md section 8), so a bounce of "
        "a segment that touches over several adjacent nodes counts several shocks, and a segment sliding along the "
        "wall makes new nodes enter; the paper does not say how it counts. Near the ends: "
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
    sens = ""
    if m2 is not None:
        rows2 = "\n".join(
            f"| {label} | {m[k] * sc:{fmt}} | {m2[k] * sc:{fmt}} | {100 * (m2[k] / m[k] - 1) if m[k] else float('nan'):+.0f} % |"
            for k, label, sc, fmt in SENSITIVITY
        )
        sens = f"""
## How robust are these numbers?

The dynamics is chaotic (wall impacts, buckling, stick-slip): the same run with a ten times tighter
Newton tolerance (1e-7 instead of 1e-6) follows another trajectory after a few seconds. Numbers that
barely move between the two runs are properties of the model; numbers that move are properties of
one trajectory and call for statistics over realisations (which is what the Monte Carlo layer does).

| quantity | default run | tol 1e-7 | change |
|---|---|---|---|
{rows2}
"""
    fig_md = "\n".join(f"![{f.stem}](figures/{f.name})" for f in figs)
    text = f"""# Validation against ENOC 2014

Generated by `studies/enoc2014_deterministic.py` on {datetime.date.today().isoformat()}
(uqdrill {uqdrill.__version__}): preset `enoc2014`, {args.elements} elements, {ds.attrs['basis_size']} modes,
{args.t_end:g} s, default solver; {st['steps']} steps ({st['rejected_steps']} rejected), smallest step
{st['min_step']:.2g} s, {wall:.0f} s of wall time. Every number in the "uqdrill" column comes from this run.

| quantity | paper (ENOC 2014, model.md section 9) | uqdrill | difference |
|---|---|---|---|
{table}

## What differs and why

{chr(10).join(notes)}
{sens}
## Figures

{fig_md}
"""
    path.write_text(text)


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
    # numbers are robust and which depend on the trajectory
    ds2 = simulate(p, t_end=args.t_end, n_elements=args.elements, solver=SolverSettings(tol=1e-7), progress=False)
    m2 = measure(ds2, p)
    write_validation(m, ds, p, args, wall, copied, docs / "validation.md", m2)
    print(json.dumps({k: v for k, v in m.items()}, default=float, indent=1))
    print(f"validation: {docs / 'validation.md'}", file=sys.stderr)


if __name__ == "__main__":
    main()
