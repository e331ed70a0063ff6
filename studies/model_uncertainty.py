"""Model uncertainty: random reduced matrices (nonparametric approach) of the ENOC 2014 drillstring.

    uqdrill run studies/model_uncertainty.py        # one case: stiffness dispersion 0.1
    python studies/model_uncertainty.py              # every case, then docs/model-uncertainty-results.md

The reduced stiffness (and mass) matrices of the ROM are random matrices of the ensemble SG+
(Soize 2000, 2005; docs/model-uncertainty.md), their germs drawn per realisation; every other
parameter keeps its ENOC 2014 value, so the spread of the results is the effect of the model
uncertainty alone. Cases (`CASES`): stiffness dispersion delta_K = 0.05, 0.1, 0.2 and mass
dispersion delta_M = 0.05, and one germ per mode family (K0.1f), 12 realisations each, 100
elements (the convergence study's mesh) over 33.85 s, quantities over [13.45, 33.85] s (the window
the window check shows settled, docs/time-averages.md: the first 13.45 s are the spin-up from
rest), plus the deterministic run (delta = 0). About 35 s of CPU per realisation (2185 s
measured for the script with its 60 realisations; the bouncing bit of the random matrices takes
small steps: the deterministic run takes 9 s), about 18 minutes on 2 idle cores.

Run as a script it runs every case into results/model_uncertainty_<case>.zarr (resuming what is
there), computes the random natural frequencies (first bending, axial, torsional) of the paper's
500-element ROM and of the study's ROM from the same germs, the SG+ ensemble checks, and writes
docs/model-uncertainty-results.md from these numbers (nothing typed in).
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from uqdrill.study import Study

#: the settled window of the window check (docs/time-averages.md): 13.45 s of spin-up, then 20.4 s;
#: 100 elements, the mesh of the convergence study
SIMULATION = {"n_elements": 100, "t_end": 33.85, "transient": 13.45, "series_interval": 0.01}
QOIS = ["rop", "n_shocks", "shock_rate", "stick_slip_severity", "bit_speed_cov", "stick_fraction", "mean_weight_on_bit",
        "efficiency", "energy_error"]
N_SAMPLES = 12
SEED = 2013
#: case name -> model_uncertainty
DISPERSIONS = {
    "K0.05": {"stiffness": 0.05},
    "K0.1": {"stiffness": 0.1},
    "K0.2": {"stiffness": 0.2},
    "M0.05": {"mass": 0.05},
    # one germ per mode family (axial, torsional, the two bending planes): no couplings between them
    "K0.1f": {"stiffness": 0.1, "germs": "families"},
}


def case_study(case: str, n_samples: int = N_SAMPLES) -> Study:
    mu = DISPERSIONS[case]
    return Study(
        name=f"model_uncertainty_{case}",
        description=f"ENOC 2014 drillstring with random reduced matrices {mu} (nonparametric approach, SG+ germs); "
                    "100 elements, window [13.45, 33.85] s",
        preset="enoc2014",
        random=None,
        rule="random",
        n_samples=n_samples,
        seed=SEED,
        qois=QOIS,
        series=["bit_velocity", "bit_rotation_speed"],
        simulation=SIMULATION,
        model_uncertainty=mu,
    )


CASES = {case: case_study(case) for case in DISPERSIONS}
study = CASES["K0.1"]

# --------------------------------------------------------------------------- the run (python studies/...)
ROOT = Path(__file__).resolve().parents[1]
LABELS = {"first_bending": "first bending", "first_axial": "first axial", "first_torsional": "first torsional"}


def _git_commit() -> str:
    try:
        return subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
    except Exception:
        return "unknown"


def _complete_store(path: Path, study: Study):
    """The store at ``path`` when it is this study's and every realisation has finished; else None.

    A complete store is only read (its numbers were computed by the code its run records name),
    so that a change of the page writer or of uqdrill since does not force a rerun."""
    from uqdrill.store.reader import open_store, status_codes
    from uqdrill.store.schema import Attr, Status

    ds = open_store(path)
    same = ds.attrs.get(Attr.STUDY_HASH) == study.hash and int(ds.sizes["realization"]) == study.n_samples
    return ds if same and not np.any(status_codes(ds) == int(Status.PENDING)) else None


def ensemble_checks(n_samples: int = 2000) -> list[dict]:
    """Sample mean, dispersion, positivity and inverse moments of SG+ germs for n = 10 and 55."""
    from uqdrill.physics.random_matrices import germ_moments, measured_dispersion, sample_germ

    rows = []
    for n in (10, 55):
        for delta in (0.1, 0.5, 0.8):
            G = sample_germ(n, delta, np.random.default_rng(n * 1000 + int(delta * 100)), size=n_samples)
            m = germ_moments(n, delta)
            mean = G.mean(axis=0)
            sd = np.sqrt(np.where(np.eye(n, dtype=bool), m["var_diagonal"], m["var_off_diagonal"]) / n_samples)
            Gi = np.linalg.inv(G)
            f2 = np.einsum("kij,kij->k", Gi, Gi)
            rows.append({
                "n": n, "delta": delta, "measured": measured_dispersion(G),
                "max_z_mean": float(np.abs((mean - np.eye(n)) / sd).max()),
                "min_eig": float(np.linalg.eigvalsh(G).min()),
                "inv_diag_mean": float(Gi[:, np.arange(n), np.arange(n)].mean()), "inv_mean_theory": m["inverse_mean"],
                "inv_f2": float(f2.mean()), "inv_f2_se": float(f2.std() / math.sqrt(n_samples)),
                "inv_f2_theory": m["inverse_frobenius_mean"],
            })
    return rows


def frequency_table(ops, mu: dict, n: int, seed: int) -> dict:
    """Random first frequencies of `ops` with `mu`, germs from the realisation streams of `seed`."""
    from threadpoolctl import threadpool_limits

    from uqdrill.physics.random_matrices import frequency_perturbation
    from uqdrill.physics.rom.random_reduced import families, randomise, tracked_frequencies
    from uqdrill.study.sampling import realisation_rng

    nom = tracked_frequencies(ops)
    with threadpool_limits(limits=1):
        samples = []
        for i in range(n):
            r = randomise(ops, mu, realisation_rng(seed, i))
            samples.append(tracked_frequencies(ops, r.matrices.stiffness, r.matrices.mass))
    lam = np.diag(ops.Kr)
    fam = families(ops)
    bend = np.concatenate([fam["bending_xy"], fam["bending_xz"]])
    pair = [int(j) for j in bend[np.argsort(lam[bend])[:2]]]
    kidx = {"first_bending": pair[0], "first_axial": int(fam["axial"][np.argmin(lam[fam["axial"]])]),
            "first_torsional": int(fam["torsional"][np.argmin(lam[fam["torsional"]])])}
    out = {}
    for name, f0 in nom.items():
        x = np.array([s[name] for s in samples])
        row = {"nominal": f0, "mean": float(x.mean()), "se": float(x.std(ddof=1) / math.sqrt(n)),
               "cov": float(x.std(ddof=1) / x.mean()), "q05": float(np.quantile(x, 0.05)),
               "q95": float(np.quantile(x, 0.95))}
        if set(mu) <= {"stiffness"} and mu.get("stiffness", 0) > 0:
            th, cov = frequency_perturbation(lam, kidx[name], mu["stiffness"], pair if name == "first_bending" else None)
            row["theory_mean"] = th * f0
            row["theory_cov"] = cov
        elif set(mu) <= {"stiffness", "germs"} and mu.get("germs") == "families" and name != "first_bending":
            # one germ per family: the theory of the family's own block (its size n_f)
            cols = fam["axial" if name == "first_axial" else "torsional"]
            th, cov = frequency_perturbation(lam[cols], int(np.flatnonzero(cols == kidx[name])[0]), mu["stiffness"])
            row["theory_mean"] = th * f0
            row["theory_cov"] = cov
        out[name] = row
    out["_n"] = n
    out["_size"] = ops.m
    return out


def qoi_table(ds, name: str) -> dict:
    from scipy import stats

    ok = ds.status.values == 1
    x = np.asarray(ds[name].values, dtype=float)[ok]
    x = x[np.isfinite(x)]
    n = x.size
    if n == 0:
        return {"n": 0}
    half = float(stats.t.ppf(0.975, n - 1) * x.std(ddof=1) / math.sqrt(n)) if n > 1 else float("nan")
    return {"n": n, "mean": float(x.mean()), "half": half, "std": float(x.std(ddof=1)) if n > 1 else float("nan"),
            "q05": float(np.quantile(x, 0.05)), "q95": float(np.quantile(x, 0.95)), "min": float(x.min()),
            "max": float(x.max())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-samples", type=int, default=N_SAMPLES)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--frequency-samples", type=int, default=2000)
    ap.add_argument("--out", default=str(ROOT / "docs" / "model-uncertainty-results.md"))
    ap.add_argument("--results", default=str(ROOT / "results"))
    args = ap.parse_args(argv)

    import uqdrill
    from uqdrill.physics.model import DrillstringModel
    from uqdrill.physics.params import Parameters
    from uqdrill.physics.rom.basis import Bands, reduced_basis
    from uqdrill.physics.fe.assembly import assemble
    from uqdrill.physics.rom.operators import build_operators
    from uqdrill.physics.simulation import quantities
    from uqdrill.store.reader import run_records
    from uqdrill.study import run

    t_start = time.perf_counter()
    started = datetime.datetime.now().astimezone()
    commit = _git_commit()  # the code that runs
    p = Parameters.preset("enoc2014")
    results = Path(args.results)
    results.mkdir(parents=True, exist_ok=True)

    # the deterministic reference (delta = 0)
    t0 = time.perf_counter()
    nominal_ds = DrillstringModel(p, **SIMULATION).dataset({})
    nominal = quantities(nominal_ds)
    t_nominal = time.perf_counter() - t0
    print(f"nominal run: {t_nominal:.1f} s", flush=True)

    stores, walls = {}, {}
    for case in DISPERSIONS:
        s = case_study(case, args.n_samples)
        path = results / f"{s.name}.zarr"
        t0 = time.perf_counter()
        ds = _complete_store(path, s) if path.exists() else None
        if ds is None:  # new, or unfinished: run it (a store of other code refuses to resume, naming the change)
            ds = run(s, store=path, workers=args.workers, resume=path.exists(), progress="log")
        stores[case] = ds
        # wall time of every `run` on the store (a resumed store: the runs that computed it)
        walls[case] = sum(float(r.get("seconds") or 0.0) for r in run_records(ds))
        print(f"{case}: {time.perf_counter() - t0:.0f} s now, {walls[case]:.0f} s over its runs, "
              f"{int((ds.status.values == 1).sum())} ok", flush=True)

    # random natural frequencies: the paper's ROM (500 elements) and the study's ROM from its germs
    t0 = time.perf_counter()
    ops500 = build_operators(reduced_basis(assemble(p, 500), Bands()), p)
    ops40 = build_operators(reduced_basis(assemble(p, SIMULATION["n_elements"]), Bands()), p)
    freq500 = {case: frequency_table(ops500, mu, args.frequency_samples, SEED + 1) for case, mu in DISPERSIONS.items()}
    freq40 = {case: frequency_table(ops40, mu, args.n_samples, SEED) for case, mu in DISPERSIONS.items()}
    ens = ensemble_checks()
    t_freq = time.perf_counter() - t0
    wall = time.perf_counter() - t_start
    write_page(Path(args.out), args, started, wall, walls, t_nominal, t_freq, nominal, nominal_ds, stores, freq500,
               freq40, ens, f"{uqdrill.__version__} (commit {commit})")
    print(f"wrote {args.out} ({wall:.0f} s)")
    return 0


QOI_ROWS = [("rop", "ROP [mm/s]", 1e3, ".3f"), ("n_shocks", "shocks in the window", 1, ".0f"),
            ("shock_rate", "shock rate [1/s]", 1, ".1f"),
            ("stick_slip_severity", "stick-slip severity (extreme over the window)", 1, ".2f"),
            ("bit_speed_cov", "bit speed sd / mean", 1, ".3f"), ("stick_fraction", "stick fraction", 1, ".3f"), ("mean_weight_on_bit", "mean WOB [kN]", 1e-3, ".1f"),
            ("efficiency", "efficiency", 1, ".3f")]


def noise_lines(stores, results: Path) -> list[str]:
    """The trajectory-noise share of each quantity's spread, for the cases with a window check next to
    their store (`uqdrill window studies/model_uncertainty.py`: case K0.1). The check's twins share
    their point's germ, so their spread is the trajectory's alone (`uqdrill.report.noise`)."""
    from uqdrill.report.noise import noise_shares
    from uqdrill.report.window import default_check_path

    L = []
    for case, ds in stores.items():
        store = results / f"{case_study(case).name}.zarr"
        path = default_check_path(store)
        shares = noise_shares(ds, store) if path.is_file() else {}
        if not shares:
            continue
        check = json.loads(path.read_text())["settings"]
        L.append(f"### 3a. Trajectory noise against the spread, case {case}\n")
        L.append(f"From the window check `{path.name}` ({check['points']} points x {check['twins']} twins over "
                 f"[0, {check['t_end']:g}] s, {check['date'][:10]}): the twins of a point share its random matrices "
                 "(the germ of the point) and differ by the perturbation of mu_fs alone, so their spread is the "
                 "trajectory noise; scaled to the study's window and set against the variance across the "
                 "realisations, whose germs differ. The random matrices explain at most 1 - share of the variance.\n")
        L.append("| quantity | mean | CoV across realisations | trajectory noise of one realisation | noise share |")
        L.append("|---|---|---|---|---|")
        for q, r in shares.items():
            L.append(f"| {q} | {r['mean']:.4g} | {100 * r['cov']:.2f} % | {100 * r['noise_rel_sd']:.2f} % | "
                     f"{100 * r['share']:.0f} % |")
        L.append("")
    return L


def write_page(path, args, started, wall, walls, t_nominal, t_freq, nominal, nominal_ds, stores, freq500, freq40, ens,
               version):
    def f(x, fmt=".4g"):
        return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)

    L = []
    L.append("# Model uncertainty: results of studies/model_uncertainty.py\n")
    from uqdrill.provenance import load_average, machine

    load = load_average()
    load_txt = "?" if load is None else f"{load:.1f}"
    L.append(f"Generated by `python studies/model_uncertainty.py` on {started:%Y-%m-%d %H:%M %Z}. Machine: {machine()}; "
             f"uqdrill {version}; this script ran {wall / 60:.1f} min "
             f"(stores already complete are only read), the study runs {sum(walls.values()) / 60:.1f} min with "
             f"{args.workers} Dask workers (1-minute load average {load_txt} at the end: the machine "
             "was shared, so wall times are upper bounds). Every number below comes from that run. The method and its "
             "decisions: [model-uncertainty.md](model-uncertainty.md).\n")

    L.append("## 1. The SG+ ensemble\n")
    L.append("2000 germs per line (`uqdrill.physics.random_matrices.sample_germ`): measured dispersion "
             "sqrt(mean ||G - I||_F^2 / n) against the declared delta, largest |z| of the sample mean of the "
             "n(n+1)/2 entries against I (z: over the theoretical standard error), smallest eigenvalue of all "
             "samples, mean diagonal of G^-1 against the theory 1/(1 - delta^2), and the mean of ||G^-1||_F^2 "
             "against its inverse-Wishart closed form.\n")
    L.append("| n | delta | measured delta | max \\|z\\| of the mean | min eigenvalue | mean diag G^-1 | theory | "
             "mean \\|\\|G^-1\\|\\|_F^2 (± se) | theory |")
    L.append("|---|---|---|---|---|---|---|---|---|")
    for r in ens:
        L.append(f"| {r['n']} | {r['delta']:g} | {r['measured']:.4f} | {r['max_z_mean']:.2f} | {r['min_eig']:.3g} | "
                 f"{r['inv_diag_mean']:.4f} | {r['inv_mean_theory']:.4f} | {r['inv_f2']:.4g} ± {r['inv_f2_se']:.2g} | "
                 f"{r['inv_f2_theory']:.4g} |")
    L.append("")

    L.append("## 2. Random natural frequencies\n")
    for title, freq, note in (
        (f"The paper's ROM (500 elements, n = {freq500['K0.1']['_size']} reduced coordinates), "
         f"{freq500['K0.1']['_n']} germs per dispersion", freq500, ""),
        (f"The study's ROM ({SIMULATION['n_elements']} elements, n = {freq40['K0.1']['_size']}), the germs of the "
         f"{freq40['K0.1']['_n']} realisations of each case", freq40, ""),
    ):
        L.append(f"### {title}\n")
        L.append("First bending: the lowest frequency of a bending mode (the pair of the two planes splits); first "
                 "axial / torsional: the random mode with the largest modal assurance with the nominal one. Theory "
                 "(stiffness only): second-order perturbation of the eigenvalues of Kr^(1/2) G Kr^(1/2) "
                 "(docs/model-uncertainty.md); its CoV delta/sqrt(2(n+1)) for a non-degenerate mode. Case K0.1f "
                 "(`germs=\"families\"`): one germ per mode family, the theory of the family's block (n = n_f); "
                 "its first bending frequency is the lower of two independent ones (no closed form here).\n")
        L.append("| case | frequency | nominal [Hz] | mean [Hz] (± se) | theory mean | CoV | theory CoV | 5 % | 95 % |")
        L.append("|---|---|---|---|---|---|---|---|---|")
        for case, tab in freq.items():
            for name, lab in LABELS.items():
                r = tab[name]
                tcov = "–" if r.get("theory_cov") is None else f"{100 * r['theory_cov']:.2f} %"
                L.append(f"| {case} | {lab} | {r['nominal']:.5g} | {r['mean']:.5g} ± {r['se']:.2g} | "
                         f"{f(r.get('theory_mean'), '.5g')} | {100 * r['cov']:.2f} % | {tcov} | "
                         f"{r['q05']:.5g} | {r['q95']:.5g} |")
        L.append("")

    L.append("## 3. The study: quantities of interest\n")
    L.append(f"{N_SAMPLES if not stores else int(next(iter(stores.values())).sizes['realization'])} realisations per case, "
             f"{SIMULATION['n_elements']} elements, window [{SIMULATION['transient']:g}, {SIMULATION['t_end']:g}] s, "
             "every parameter at its ENOC 2014 value. Mean ± the half-width of its 95 % Student interval, "
             "standard deviation, 5-95 % range. The deterministic run (delta = 0) on the left.\n")
    L.append("| quantity | delta = 0 | " + " | ".join(stores) + " |")
    L.append("|---|---|" + "---|" * len(stores))
    for name, lab, scale, fmt in QOI_ROWS:
        cells = []
        for case, ds in stores.items():
            q = qoi_table(ds, name)
            cells.append(f"{q['mean'] * scale:{fmt}} ± {q['half'] * scale:{fmt}} (sd {q['std'] * scale:{fmt}}; "
                         f"{q['q05'] * scale:{fmt}} .. {q['q95'] * scale:{fmt}})" if q["n"] else "–")
        L.append(f"| {lab} | {nominal[name] * scale:{fmt}} | " + " | ".join(cells) + " |")
    L.append("")
    L.append("| case | ok | failed | wall time of its runs | largest energy residual [J] | median energy residual [J] |")
    L.append("|---|---|---|---|---|---|")
    L.append(f"| delta = 0 | 1 | 0 | {t_nominal:.0f} s | {nominal['energy_error']:.3g} | {nominal['energy_error']:.3g} |")
    for case, ds in stores.items():
        st = ds.status.values
        e = np.asarray(ds.energy_error.values, float)[st == 1]
        L.append(f"| {case} | {int((st == 1).sum())} | {int((st == 2).sum())} | {walls[case]:.0f} s | "
                 f"{f(float(e.max()) if e.size else None, '.3g')} | {f(float(np.median(e)) if e.size else None, '.3g')} |")
    e_in = float(nominal_ds.work_imposed[-1])
    L.append(f"\nEnergy injected at x = 0 by the deterministic run over the {SIMULATION['t_end']:g} s: {e_in:.4g} J. The energy residual "
             "(mechanical energy change minus all works, computed by the kernel from the transformed operators) is the "
             "certificate that the random operators are consistent (docs/model.md, section 7).\n")

    L += noise_lines(stores, Path(args.results))

    # observations computed from the run
    L.append("## 4. What the numbers say\n")
    wob0 = nominal["mean_weight_on_bit"]
    step = int(round(SIMULATION["series_interval"] / float(nominal_ds.attrs["output_interval"])))
    t0 = nominal_ds.time.values[::step]
    off0 = float(np.mean(nominal_ds.bit_velocity.values[::step][t0 >= SIMULATION["transient"]] <= 0.0))
    for case, ds in stores.items():
        ok = ds.status.values == 1
        wob = np.asarray(ds.mean_weight_on_bit.values, float)[ok]
        rop = np.asarray(ds.rop.values, float)[ok]
        ss = np.asarray(ds.stick_slip_severity.values, float)[ok]
        win = ds.time.values >= SIMULATION["transient"]
        off = np.mean(np.asarray(ds.bit_velocity.values, float)[ok][:, win] <= 0.0, axis=1)
        high = np.mean(wob > 1.5 * wob0)
        why = (", so the large mean WOB comes from impacts of a bouncing bit" if high > 0.1 and off.mean() > off0 + 0.05
               else "")
        L.append(f"- {case}: {100 * high:.0f} % of the realisations have a mean WOB above 1.5 times "
                 f"the deterministic {wob0 / 1e3:.1f} kN; the bit is off bottom (velocity <= 0, no WOB) during "
                 f"{100 * off.mean():.0f} % of the window on average (deterministic run: {100 * off0:.0f} %, same "
                 f"{SIMULATION['series_interval'] * 1e3:g} ms grid){why}; ROP below the deterministic value in "
                 f"{100 * np.mean(rop < nominal['rop']):.0f} %, "
                 f"stick-slip severity above it in {100 * np.mean(ss > nominal['stick_slip_severity']):.0f} %.")
    k01 = freq500["K0.1"]
    L.append(f"- The frequencies move little: with delta_K = 0.1 the CoV of the first axial frequency of the paper's ROM "
             f"is {100 * k01['first_axial']['cov']:.2f} % (theory {100 * k01['first_axial']['theory_cov']:.2f} %), "
             f"while the quantities of interest above spread far more: the random matrices also couple the mode "
             "families that the straight-tube model keeps apart (axial, torsional, the two bending planes), and the "
             "drilling dynamics (bit law, impacts) is sensitive to those couplings (docs/model-uncertainty.md).")
    if "K0.1f" in stores and "K0.1" in stores:
        def wob_mean(case):
            ds = stores[case]
            return float(np.nanmean(np.asarray(ds.mean_weight_on_bit.values, float)[ds.status.values == 1]))

        def sd(case, name):
            ds = stores[case]
            return float(np.nanstd(np.asarray(ds[name].values, float)[ds.status.values == 1], ddof=1))
        f01 = freq500.get("K0.1f", {}).get("first_axial", {})
        L.append(f"- One germ per mode family (K0.1f: the same delta_K = 0.1, no coupling between the families): the "
                 f"first axial frequency of the paper's ROM spreads more (CoV {100 * f01.get('cov', float('nan')):.2f} % "
                 f"against {100 * k01['first_axial']['cov']:.2f} % with one germ for the whole matrix), while the mean "
                 f"WOB is {wob_mean('K0.1f') / 1e3:.1f} kN (K0.1: {wob_mean('K0.1') / 1e3:.1f} kN, deterministic "
                 f"{wob0 / 1e3:.1f} kN) and the standard deviation of ROP {sd('K0.1f', 'rop') * 1e3:.3f} mm/s (K0.1: "
                 f"{sd('K0.1', 'rop') * 1e3:.3f} mm/s)."
                 + (" What moves the drilling quantities under one germ for the whole matrix is therefore the coupling "
                    "it puts between the mode families (above all the soft bending modes and the stiff axial ones, "
                    "docs/model-uncertainty.md section 1), not the spread of the natural frequencies: choose `germs` "
                    "knowingly." if sd('K0.1f', 'rop') < 0.5 * sd('K0.1', 'rop')
                    and f01.get('cov', 0.0) > k01['first_axial']['cov'] else ""))
    L.append("")
    path.write_text("\n".join(L) + "\n", encoding="utf-8")


if __name__ == "__main__":
    sys.exit(main())
