"""Which uncertain parameter drives ROP, shocks and stick-slip? Sobol' indices of the drillstring.

    uqdrill run studies/sensitivity.py                     # -> results/sensitivity.zarr
    uqdrill run studies/sensitivity.py --n-samples 576     # 64 base points (extends the store)
    uqdrill report results/sensitivity.zarr                # sensitivity section, bar charts, verdicts
    uqdrill surrogate results/sensitivity.zarr --qoi rop --degree 2

Seven uncertain parameters of the ENOC 2014 drillstring (Cunha Jr, Soize & Sampaio), all
independent, each around its Table 1 value:

* wall contact: friction mu_FS ~ U(2.5e-4, 7.5e-4) (+-50 %), stiffness k_FS1 ~ LogNormal
  (median 1e10 N/m, log-sd 0.3), damping c_FS ~ U(0.5e-3, 1.5e-3) (+-50 %);
* bit-rock: alpha_BR ~ Gamma (mean 180 s/m, CoV 10 %, the maximum-entropy model of
  bit_rock_uncertainty.py), Gamma_BR ~ Gamma (mean 250 kN, CoV 10 %), mu_BR ~ U(0.02, 0.06)
  (+-50 %);
* structural damping c ~ U(0.005, 0.015) 1/s (+-50 %).

The indices are relative to these ranges: a parameter known to +-50 % can only look more
important than one known to 10 %. A pick-freeze design (rule "saltelli", Saltelli 2010)
with scrambled Sobol' base points: each base point costs d + 2 = 9 realisations; 32 base
points = 288 realisations at creation; `--n-samples 576` extends to 64 base points (the same
Sobol' sequence continued). Mesh and window: 100 elements (the convergence study's mesh) over
33.85 s, quantities over [13.45, 33.85] s, the window the window check shows settled
(docs/time-averages.md): the first 13.45 s are the spin-up of the string from rest. About 11 s
of CPU per realisation (3070 s measured for the 288), so they take about 26 minutes on 2 idle cores. docs/sensitivity.md gives
the results, what the earlier 3 s window said and what changed.
"""

import math

import chaospy

from uqdrill.study import Study

N_BASE = 32  # base points at creation (tuples of 9 realisations)
D = 7
#: the settled window of the window check (docs/time-averages.md): 13.45 s of spin-up, then 20.4 s;
#: 100 elements, the mesh of the convergence study
SIMULATION = {"n_elements": 100, "t_end": 33.85, "transient": 13.45}

study = Study(
    name="sensitivity",
    description="Sobol' indices of ROP, impact episodes, stick-slip and efficiency against mu_FS, k_FS1, c_FS, "
                "alpha_BR, Gamma_BR, mu_BR and c (independent, around ENOC 2014 Table 1); 100 elements, "
                "window [13.45, 33.85] s",
    preset="enoc2014",
    random={
        "mu_fs": chaospy.Uniform(2.5e-4, 7.5e-4),
        "k_fs1": chaospy.LogNormal(math.log(1e10), 0.3),
        "c_fs": chaospy.Uniform(0.5e-3, 1.5e-3),
        # Gamma(k, theta): mean k theta, CoV 1/sqrt(k) = 10 %
        "alpha_br": chaospy.Gamma(100.0, scale=1.8),
        "gamma_br": chaospy.Gamma(100.0, scale=2500.0),
        "mu_br": chaospy.Uniform(0.02, 0.06),
        "c": chaospy.Uniform(0.005, 0.015),
    },
    rule="saltelli",
    sensitivity={"base": "sobol", "second_order": False},
    n_samples=N_BASE * (D + 2),
    seed=2012,
    qois=["rop", "mean_weight_on_bit", "shock_rate", "stick_slip_severity", "bit_speed_cov", "efficiency",
          "mean_torque_on_bit", "max_lateral_displacement"],
    simulation=SIMULATION,
)


# ---------------------------------------------------------------- docs/sensitivity.md from the run
def _write_docs() -> None:
    """Write the section "The drillstring study: results" of docs/sensitivity.md from the store and
    its report (run `uqdrill report results/sensitivity.zarr` first)."""
    import json
    import subprocess
    from pathlib import Path

    import numpy as np
    import xarray as xr

    from uqdrill.provenance import machine, update_markdown_section

    root = Path(__file__).resolve().parents[1]
    store = root / "results" / "sensitivity.zarr"
    summary = json.loads((root / "results" / "sensitivity_report" / "summary.json").read_text())
    ds = xr.open_zarr(store, consolidated=False)
    runs = json.loads(ds.attrs["runs"])
    wall = np.asarray(ds.wall_time.values, dtype=float)
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, check=True).stdout.strip()
    except Exception:  # pragma: no cover - not a checkout
        commit = "?"
    sens = summary["sensitivity"]["quantities"]
    acc = summary["accounting"]
    k = json.loads(ds.attrs["saltelli"])["tuple_size"]
    started = runs[0]["started"][:10] if runs else "?"
    lines = [
        f"Run of `uqdrill run studies/sensitivity.py` (uqdrill at commit {commit}), {started}, {machine()}, "
        f"{runs[-1].get('workers', '?') if runs else '?'} worker processes on a machine shared with other jobs: "
        f"{acc['n_total']:,} realisations "
        f"({acc['n_total'] // k} base points x {k}), {acc['n_ok']:,} ok, {acc['n_failed']:,} failed; driver wall "
        f"time {sum(r.get('seconds') or 0 for r in runs) / 60:.1f} min over {len(runs)} run(s); model time per "
        f"realisation {np.nanmean(wall):.2f} s (median {np.nanmedian(wall):.2f} s, max {np.nanmax(wall):.2f} s). "
        f"Report: `uqdrill report results/sensitivity.zarr`.",
        "",
        "Verdicts of the report:",
        "",
    ]
    for name, q in sens.items():
        v = q["sampling"]["verdict"]
        p = q.get("pce") or {}
        if p.get("q2") is not None:
            v += f"; PCE degree {p['degree']}: Q² = {p['q2']:.3f}"
        lines.append(f"* `{v}`")
    for name, q in sens.items():
        s, p = q["sampling"], q.get("pce") or {}
        lines += ["", f"**{name}** ({s['ci_method']}; PCE degree {p.get('degree', '–')}, "
                      f"Q² = {p['q2']:.3f})" if p.get("q2") is not None else f"**{name}** ({s['ci_method']})", "",
                  "| input | S_i | 95 % interval | ST_i | 95 % interval | PCE S_i | PCE ST_i |",
                  "|---|---|---|---|---|---|---|"]
        def num(x):  # an interval is undefined (None) when the bootstrap resamples are all equal (c_fs)
            return "–" if x is None else f"{x:.3f}"

        for inp in s["inputs"]:
            f, t = s["first"][inp], s["total"][inp]
            pf = num(p["first"][inp]) if p.get("q2") is not None else "–"
            pt = num(p["total"][inp]) if p.get("q2") is not None else "–"
            lines.append(f"| {inp} | {num(f['value'])} | [{num(f['low'])}, {num(f['high'])}] | {num(t['value'])} | "
                         f"[{num(t['low'])}, {num(t['high'])}] | {pf} | {pt} |")
    y = {n: np.asarray(ds[n].values, dtype=float).reshape(-1, k) for n in sens}
    same = {n: int(np.sum(y[n][:, 2 + s_i] == y[n][:, 0])) for n in sens
            for s_i in [list(sens[n]["sampling"]["inputs"]).index("c_fs")]}
    lines += ["", "Tuples in which changing c_fs alone (A -> AB_c_fs) left the quantity bit for bit unchanged: "
              + ", ".join(f"{n} {c} of {acc['n_total'] // k}" for n, c in same.items()) + "."]
    rop = summary["quantities"]["rop"]
    lines += ["", f"Mean ROP over the window (A and B rows): {rop['mean'] * 3600:.3f} m/h "
                  f"({rop['mean'] * 1000:.4f} mm/s), against the imposed feed v0 = 5 m/h at the top."]
    lines += _noise_lines(ds, store, summary)
    update_markdown_section(root / "docs" / "sensitivity.md", "The drillstring study: results", "\n".join(lines))


def _noise_lines(ds, store, summary) -> list[str]:
    """The window check of the study and the trajectory-noise share of each quantity's spread."""
    from uqdrill.report.noise import noise_shares

    w = summary.get("window") or {}
    out = ["", f"**Window check** (`uqdrill window studies/sensitivity.py --t-end 45 --twins 3 --samples 2`, "
               f"its JSON `results/sensitivity.window.json`): {w.get('line', 'none')}."]
    out += [f"* {x}" for x in w.get("warnings", [])]
    shares = noise_shares(ds, store)
    if shares:
        out += ["", "Trajectory noise against the spread across the inputs (`uqdrill.report.noise`: the twins' sd of the "
                "check, scaled to the study's window, over the variance across the realisations; the inputs explain at "
                "most 1 - share of the variance):", "",
                "| quantity | mean | CoV across realisations | trajectory noise of one realisation | noise share |",
                "|---|---|---|---|---|"]
        for q, r in shares.items():
            out.append(f"| {q} | {r['mean']:.4g} | {100 * r['cov']:.2f} % | {100 * r['noise_rel_sd']:.2f} % | "
                       f"{100 * r['share']:.0f} % |")
    return out


if __name__ == "__main__":
    _write_docs()
