"""The paper configuration (500 elements, 57 modes, 20 s) on one core, and a study of it.

Measures, in one run:
* compile time of the numba kernel (fresh cache directory);
* wall and CPU time of the 20 s simulation, kernel only, on one core (median of --repeat runs);
  steps and Newton iterations per simulated second, microseconds per iteration;
* the whole process `uqdrill simulate --t-end 20`: wall time (median) and peak memory (max RSS);
* the speed ratio of the numba kernel to its NumPy twin on a short window;
* where the time goes: each part of a step timed alone inside a compiled loop, times its count;
* a study of 16 realisations of the paper configuration on 2 workers: realisations per hour;
* the regression check: the QoIs of the convergence study's mesh cases (5 s, 100 / 250 / 500
  elements) against benchmarks/reference/convergence_issue8.json (the kernel of commit 5f712a1),
  beside the change a 10x tighter solver tolerance makes on the same cases.
Writes the section "Nonlinear simulation" of docs/performance.md.

Run: python benchmarks/bench_simulate.py [--t-end 20] [--repeat 3] [--no-study] [--no-write]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _perfdoc import stamp, update_section  # noqa: E402

from uqdrill.provenance import load_average  # noqa: E402

ONE_CORE_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
REFERENCE = HERE / "reference" / "convergence_issue8.json"


def _py(code: str, env_extra: dict | None = None, one_core: bool = True, tree: Path | None = None):
    """The JSON of the last line ``code`` prints, run in a process of its own with single-threaded BLAS
    (on core 0 with ``one_core``). ``tree``: a directory holding the `uqdrill` package to run instead of
    the installed one (first on PYTHONPATH, run from / so that no checkout shadows it)."""
    env = dict(os.environ)
    env.update(ONE_CORE_ENV)
    env.update(env_extra or {})
    if tree is not None:
        env["PYTHONPATH"] = str(tree) + os.pathsep + env.get("PYTHONPATH", "")
    cmd = [sys.executable, "-c", textwrap.dedent(code)]
    if one_core and sys.platform.startswith("linux"):
        cmd = ["taskset", "-c", "0"] + cmd
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True,
                         cwd="/" if tree is not None else None)
    return json.loads(out.stdout.strip().splitlines()[-1])


COMPILE = """
import json, time
t0 = time.perf_counter()
import uqdrill
from uqdrill.physics.simulation import run_simulation
t1, c1 = time.perf_counter(), time.process_time()
run_simulation(t_end=0.01, n_elements=10, progress=False)
t2, c2 = time.perf_counter(), time.process_time()
run_simulation(t_end=0.01, n_elements=10, progress=False)
t3, c3 = time.perf_counter(), time.process_time()
print(json.dumps({"import": t1 - t0, "first": t2 - t1, "second": t3 - t2, "first_cpu": c2 - c1, "second_cpu": c3 - c2}))
"""

KERNEL = """
import json, time
import numpy as np
import uqdrill
from uqdrill.physics.simulation import Drillstring, SimulationSettings
from uqdrill.physics.integrate.solver import integrate
p = uqdrill.Parameters.preset("enoc2014")
t0 = time.perf_counter()
d = Drillstring(p, 500)
build = time.perf_counter() - t0
s = SimulationSettings(t_end={t_end})
integrate(d.ops, p, s.solver, 0.01, np.arange(11) * 1e-3)  # cached compile
c0, t0 = time.process_time(), time.perf_counter()
r = integrate(d.ops, p, s.solver, s.t_end, s.output_grid(), s.snapshots())
print(json.dumps({{"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0, "build": build,
                  "stats": r.stats, "basis": int(d.ops.m)}}))
"""

TWIN = """
import json, time
import numpy as np
import uqdrill
from uqdrill.physics.simulation import Drillstring
from uqdrill.physics.integrate.solver import integrate, SolverSettings
p = uqdrill.Parameters.preset("enoc2014")
d = Drillstring(p, 500)
t = np.arange(0, {w} + 1e-12, 1e-3)
s = SolverSettings(t_startup=0.0)  # the twin is slow: no start-up phase on this short window
integrate(d.ops, p, s, 0.01, t[:11])
out = {{}}
res = {{}}
for k in ("numba", "numpy"):
    t0 = time.perf_counter()
    res[k] = integrate(d.ops, p, s, {w}, t, kernel=k)
    out[k] = time.perf_counter() - t0
    out[k + "_steps"] = res[k].stats["steps"]
    out[k + "_iterations"] = res[k].stats["iterations"]
out["max_rel_diff"] = float(np.abs(res["numba"].eta - res["numpy"].eta).max() / np.abs(res["numpy"].eta).max())
print(json.dumps(out))
"""

PARTS = """
import json, time
import numpy as np
import numba
import uqdrill
from uqdrill.physics.integrate.phases import cachekey
# the loops below call functions compiled for compiled callers only (`phases.jit.jcompile`, `jcall`):
# compiled as an entry of the kernel's (`phases.linking`), they link those functions' whole call tree
if cachekey.LINKING:
    from uqdrill.physics.integrate.phases.linking import EntryCompiler
    def njit(fn):
        return numba.njit(pipeline_class=EntryCompiler)(fn)
else:
    njit = numba.njit
from uqdrill.physics.simulation import Drillstring, run_simulation
from uqdrill.physics.integrate import newmark as nk, contract as kc
from uqdrill.physics.integrate.phases import geometric, local, woodbury
from uqdrill.physics.integrate.solver import SolverSettings, kernel_operators, kernel_settings
p = uqdrill.Parameters.preset("enoc2014")
d = Drillstring(p, 500)
ops = kernel_operators(d.ops, p)
m, nn = d.ops.m, d.ops.n_nodes
out = run_simulation(p, t_end=1.0, n_elements=500, model=d, progress=False, output_interval=1e-2,
                     snapshot_times=[], keep_modal_coordinates=True)
eta = out["modal_coordinates"][-1].copy()
etad = np.zeros(m)
F, KG = np.zeros(m), np.zeros((m, m))
dg, parts, delta = np.zeros(kc.N_DG), np.zeros((kc.N_PARTS, m)), np.zeros(nn)
z, d0, cand, eng = np.zeros(nn), np.full(nn, -1e-3), np.zeros(nn, np.int64), np.zeros(nn, np.int8)
axq = np.zeros(ops.gp_u_cols.size)
rref = np.hypot(d.ops.nd_v.mat @ eta[d.ops.nd_v.cols], d.ops.nd_w.mat @ eta[d.ops.nd_w.cols])
A = np.eye(m) + 2.5e-4 * (ops.c * np.eye(m) + ops.omega * ops.Gr) + 1.6e-8 * ops.Kr
Ainv = np.linalg.inv(A)
D = ops.c * np.eye(m) + ops.omega * ops.Gr
st = kc.State(sf=np.zeros(kc.N_SF), si=np.zeros(kc.N_SI, np.int64), eta=eta, etad=etad, etadd=np.zeros(m), KG=KG,
              accel=np.zeros(m), delta=d0, xv=z, xw=z, r_ref=rref, eta_ref=eta, engaged=eng, fparts=parts, axq=axq,
              erow=np.zeros(kc.N_E))
w = nk.new_work(st, ops)

@njit
def geo(n, eta, ops, F, axq, w):
    s = 0.0
    for _ in range(n):  # the kernel's call: its work arrays and the tensors as planes (contract.Work)
        s += geometric.geometric_force(eta, ops, F, axq, w.geo_Yv, w.geo_Yw, w.geo_p, w.geo_Pv, w.geo_Pw)
    return s

@njit
def gyro(n, etad, ops, F, w):
    for _ in range(n):
        local.gyroscopic_force(etad, w.gyro_T, ops.nd_tx_cols, ops.nd_ty_cols, ops.nd_tz_cols, F, w.gyro_h)

@njit
def tan(n, eta, ops, KG, w):
    for _ in range(n):  # the kernel's call, with the tensors as planes of its work arrays
        geometric.geometric_tangent(eta, ops, KG, w.geo_Pv, w.geo_Pw)

@njit
def loc(n, eta, etad, ops, st, w, F):
    local.screen_blocks(ops.contact_nodes, st.r_ref, st.engaged, st.delta, w.screen_blk)
    for _ in range(n):  # the call of a Newton iteration: the candidates only, screened by blocks
        nk.local_forces(eta, etad, ops, st, w, F, 1, True, False, kc.SCREEN_CANDIDATES)

@njit
def inv(n, A):
    for _ in range(n):
        B = np.linalg.inv(A)

@njit
def solve(n, eta, etad, F, ops, D, Ainv, fconst):
    s = 0.0
    for _ in range(n):
        r = etad - F - fconst + np.dot(D, etad) + np.dot(ops.Kr, eta)
        s += np.dot(Ainv, r)[0]
    return s

@njit
def wood(n, nodes, dt, st, ops, cfg, w):
    # the Woodbury update's factors for the bit and `nodes` nodes in contact (`phases.woodbury.factor`),
    # with the inverse Ainv in the cache's slot 0
    s = 0
    for j in range(nodes):
        w.tan_nodes[j] = 100 + 50 * j
        w.tan_coef[j, 0] = 1e6
        w.tan_coef[j, 1] = 1e6
    w.dg[kc.D_NTAN] = nodes
    w.inv_at[1] = 0
    woodbury.bit_products(w.invT_store[0], w.wb_vals, w.wb_idx, w.bit_ZT[0])
    for _ in range(n):
        s += woodbury.factor(dt, st, ops, cfg, w)
    return s

w.inv_store[0][:] = Ainv
w.invT_store[0][:] = Ainv.T
cfg = kernel_settings(SolverSettings(), 1.0, 2.5e-4)

def T(f, n, *a):
    f(2, *a)
    best = 1e9
    for _ in range(7):
        t0 = time.perf_counter()
        f(n, *a)
        best = min(best, (time.perf_counter() - t0) / n)
    return best

print(json.dumps({
    "geometric_force": T(geo, 5000, eta, ops, F, axq, w),
    "gyroscopic_force": T(gyro, 5000, eta, ops, F, w),  # eta as a velocity vector: the cost does not depend on it
    "geometric_tangent": T(tan, 1000, eta, ops, KG, w),
    "local_forces": T(loc, 5000, eta, etad, ops, st, w, F),
    "inverse": T(inv, 500, A),
    "residual_and_solve": T(solve, 5000, eta, etad, F, ops, D, Ainv, w.fconst),
    "low_rank_setup": T(wood, 2000, 2, 2.5e-4, st, ops, cfg, w),
    "m": m, "n_nodes": nn}))
"""

STUDY = """
import json, time, chaospy
from uqdrill.study import Study, run
study = Study(name="bench_paper_study", preset="enoc2014", random={{"mu_fs": chaospy.Uniform(2.5e-4, 7.5e-4)}},
              rule="random", n_samples={n}, seed=11, qois=["rop", "n_shocks", "energy_error"],
              simulation={{"n_elements": 500, "t_end": {t_end}}})
t0 = time.perf_counter()
ds = run(study, store="{store}", workers=2, progress=False)
wall = time.perf_counter() - t0
ok = int((ds.status.values == 1).sum())
print(json.dumps({{"wall": wall, "ok": ok, "model_seconds": float(ds.wall_time.values.mean())}}))
"""

CASES = """
import json
from uqdrill import Parameters
from uqdrill.physics.integrate.solver import SolverSettings
from uqdrill.physics.simulation import run_simulation
out = {}
for n in (100, 250, 500):
    for tol in (1e-6, 1e-7):
        o = run_simulation(Parameters.preset("enoc2014"), t_end=5.0, n_elements=n, solver=SolverSettings(tol=tol),
                           snapshot_times=[], progress=False)
        out[f"{n} {tol:g}"] = {"rop_mm_s": float(o["rop"]) * 1e3, "n_shocks": int(o["n_shocks"]),
                                "mean_impact_speed": float(o["mean_impact_speed"]),
                                "energy_error_J": float(o["energy_error"])}
print(json.dumps(out))
"""


ENSEMBLE = """
import json
import numpy as np
from uqdrill import Parameters
from uqdrill.physics.integrate.solver import SolverSettings
from uqdrill.physics.simulation import run_simulation
Q = ("rop", "n_shocks", "mean_impact_speed", "stick_slip_severity", "efficiency")
settings = {"before (contact step 0.1 ms, tangent every 5 steps)": dict(dt_contact=1e-4, geometric_tangent_every=5),
            "this kernel (defaults)": {}, "this kernel, tol 1e-7": dict(tol=1e-7)}
out = {}
for name, kw in settings.items():
    rows = []
    for k in range(5):  # five trajectories: mu_fs perturbed by 1e-3 relative (chaos decorrelates them)
        o = run_simulation(Parameters.preset("enoc2014", mu_fs=5e-4 * (1 + 1e-3 * k)), t_end=5.0, n_elements=250,
                           transient=1.0, solver=SolverSettings(**kw), snapshot_times=[], progress=False)
        rows.append([float(o[q]) for q in Q] + [json.loads(o.attrs["solver_stats"])["iterations"]])
    a = np.array(rows)
    out[name] = {"mean": a.mean(0).tolist(), "se": (a.std(0, ddof=1) / np.sqrt(len(a))).tolist()}
print(json.dumps(out))
"""


def ensemble_table(ens: dict) -> str:
    labels = ("ROP [mm/s]", "episodes", "mean impact speed [m/s]", "stick-slip severity", "efficiency", "iterations")
    scale = (1e3, 1, 1, 1, 1, 1)
    head = "| setting | " + " | ".join(labels) + " |\n|" + "---|" * (len(labels) + 1)
    rows = [f"| {name} | " + " | ".join(f"{m * sc:.4g} +- {e * sc:.2g}" for m, e, sc in zip(d["mean"], d["se"], scale)) + " |"
            for name, d in ens.items()]
    return head + "\n" + "\n".join(rows)


def whole_process(t_end: float, repeat: int) -> tuple[list[float], float]:
    """Wall time of each run and the peak RSS of the largest one, each child's own (os.wait4:
    RUSAGE_CHILDREN would report the largest child this benchmark ever waited for)."""
    walls, peak = [], 0.0
    env = dict(os.environ)
    env.update(ONE_CORE_ENV)
    for _ in range(repeat):
        cmd = [sys.executable, "-m", "uqdrill", "simulate", "--t-end", str(t_end), "--no-progress"]
        if sys.platform.startswith("linux"):
            cmd = ["taskset", "-c", "0"] + cmd
        with tempfile.TemporaryFile() as err:
            t0 = time.perf_counter()
            proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=err)
            _, status, usage = os.wait4(proc.pid, 0)
            walls.append(time.perf_counter() - t0)
            proc.returncode = os.waitstatus_to_exitcode(status)
            if proc.returncode:
                err.seek(0)
                raise RuntimeError(f"{' '.join(cmd)} failed: {err.read().decode(errors='replace')[-2000:]}")
        peak = max(peak, usage.ru_maxrss / 1024)  # kB on Linux
    return walls, peak


def regression(cases: dict) -> str:
    ref = json.loads(REFERENCE.read_text())["results"]["mesh"]
    ref = {r["n_elements"]: r for r in ref}
    rows = []
    for n in (100, 250, 500):
        a, b, r = cases[f"{n} 1e-06"], cases[f"{n} 1e-07"], ref[n]
        for q, label, fmt in (("rop_mm_s", "ROP [mm/s]", ".4f"), ("n_shocks", "episodes", ".0f"),
                              ("mean_impact_speed", "mean impact speed [m/s]", ".3f")):
            change = a[q] / r[q] - 1.0
            spread = b[q] / a[q] - 1.0
            rows.append(f"| {n} | {label} | {r[q]:{fmt}} | {a[q]:{fmt}} | {100 * change:+.2f} % | {b[q]:{fmt}} | "
                        f"{100 * spread:+.2f} % |")
        rows.append(f"| {n} | energy error [J] | {r['energy_error_J']:.3g} | {a['energy_error_J']:.3g} | | "
                    f"{b['energy_error_J']:.3g} | |")
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--t-end", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--twin-window", type=float, default=0.1)
    ap.add_argument("--study-n", type=int, default=16)
    ap.add_argument("--no-study", action="store_true")
    ap.add_argument("--no-write", action="store_true")
    a = ap.parse_args()
    load0 = load_average()
    with tempfile.TemporaryDirectory() as cache:
        comp = _py(COMPILE, {"NUMBA_CACHE_DIR": cache})
    compile_s = comp["first"] - comp["second"]
    compile_cpu = comp["first_cpu"] - comp["second_cpu"]  # CPU time: what a shared machine does not inflate
    runs = [_py(KERNEL.format(t_end=a.t_end)) for _ in range(a.repeat)]
    wall = statistics.median(r["wall"] for r in runs)
    cpu = statistics.median(r["cpu"] for r in runs)
    st = runs[0]["stats"]
    steps, it = st["steps"], st["iterations"]
    proc_walls, peak = whole_process(a.t_end, a.repeat)
    twin = _py(TWIN.format(w=a.twin_window))
    parts = _py(PARTS)
    cases = _py(CASES)
    ens = _py(ENSEMBLE)
    study = None
    if not a.no_study:
        with tempfile.TemporaryDirectory() as tmp:
            study = _py(STUDY.format(n=a.study_n, t_end=a.t_end, store=str(Path(tmp) / "s.zarr")), one_core=False)
    n_attempts = steps + st["rejected_steps"]
    est = {
        "Newton iterations: geometric force (modal tensors)": it * parts["geometric_force"],
        "Newton iterations: wall, friction, bit, gyroscopic forces (screened nodes)": (it + steps) * parts["local_forces"],
        "Newton iterations: residual and solve": it * parts["residual_and_solve"],
        "low-rank (Woodbury) update of the local tangents (per step attempt)": n_attempts * parts["low_rank_setup"],
        "inverses of the iteration matrix (cache misses)": st["tangent_refreshes"] * parts["inverse"],
        "geometric tangents (every 20 steps)": st["geometric_tangents"] * parts["geometric_tangent"],
    }
    other = cpu - sum(est.values())
    rows = "\n".join(f"| {k} | {v:.2f} | {100 * v / cpu:.0f} % |" for k, v in est.items())
    rows += f"\n| rest (predictor, energy balance, episodes, outputs, step control, chunk calls) | {other:.2f} | {100 * other / cpu:.0f} % |"
    ratio = twin["numpy"] / twin["numba"]
    study_rows = ""
    if study:
        per_hour = 3600.0 * study["ok"] / study["wall"]
        study_rows = (f"| study of {a.study_n} realisations of the paper configuration, 2 workers (LocalCluster, start-up "
                      f"included) | {study['wall']:.0f} s: **{per_hour:.0f} realisations per hour** "
                      f"({study['model_seconds']:.1f} s per realisation in the model) |\n")
    body = f"""{stamp()} Load average {load0 if load0 is None else f'{load0:.1f}'} when the benchmark started
(other jobs were running on the machine: CPU seconds are the cost of the kernel on one core, wall time also
holds the time other processes took the core).

`benchmarks/bench_simulate.py`, preset `enoc2014`, 500 elements, {runs[0]['basis']} modes, {a.t_end:g} s simulated,
default solver (Newton, dt 2.5 ms, contact step 0.25 ms, discrete-gradient wall), one core (`taskset -c 0`,
single-threaded BLAS); medians of {a.repeat} runs.

| measure | value | target |
|---|---|---|
| kernel, CPU time of the {a.t_end:g} s simulation | **{cpu:.1f} s** | <= 10 s (stretch 5 s) |
| kernel, wall time | {wall:.1f} s (runs: {', '.join(f"{r['wall']:.1f}" for r in runs)}) | |
| steps per simulated second / Newton iterations per simulated second | {steps / a.t_end:.0f} / {it / a.t_end:.0f} | |
| microseconds per iteration, everything included (CPU) | **{1e6 * cpu / it:.1f} us** | <= 25 us |
| `uqdrill simulate --t-end {a.t_end:g}`, whole process wall time | {statistics.median(proc_walls):.1f} s (runs: {', '.join(f'{w:.1f}' for w in proc_walls)}) | |
| peak memory of that process (max RSS) | **{peak:.0f} MB** | <= 250 MB |
{study_rows}| FE model + reduced basis + operators | {runs[0]['build']:.2f} s | |
| numba compile (fresh cache; cached afterwards), CPU time (wall time) | {compile_cpu:.1f} s ({compile_s:.1f} s) | |
| numba kernel vs NumPy twin on {a.twin_window:g} s ({twin['numba_steps']} steps each, no start-up phase) | {twin['numba']:.2f} s vs {twin['numpy']:.2f} s: **{ratio:.0f}x**; states agree to {twin['max_rel_diff']:.1e} | |
| steps / rejected (for contact) / iterations / inverses / geometric tangents | {steps} / {st['rejected_steps']} ({st['rejected_for_contact']}) / {it} / {st['tangent_refreshes']} / {st['geometric_tangents']} | |
| energy residual of the run | {st['energy_error']:.3g} J | < 400 J |

The fresh compile by compiled function, and the functions compiled for more than one signature:
`python benchmarks/compile_profile.py`. On a shared machine compare a change with its base side by
side (one core each), not with a number measured at another load.

Where the time goes (each part timed alone inside a compiled loop on a state of this run, times its count):

| part | s | share of the CPU time |
|---|---|---|
{rows}

Per call: geometric force {1e6 * parts['geometric_force']:.1f} us, local forces {1e6 * parts['local_forces']:.1f} us
({parts['n_nodes']} nodes screened; of it the gyroscopic force {1e6 * parts['gyroscopic_force']:.1f} us), residual and solve {1e6 * parts['residual_and_solve']:.1f} us, low-rank update with the bit and two
nodes {1e6 * parts['low_rank_setup']:.1f} us, inverse of the {parts['m']}x{parts['m']} iteration matrix {1e6 * parts['inverse']:.0f} us,
geometric tangent {1e6 * parts['geometric_tangent']:.1f} us.

What made it faster than the first energy-consistent kernel (17-25 s on this machine; the target was 20 s): the
geometric energy of the static correction and the gyroscopic force as modal tensors (no Gauss-point or
node sums in the iterations), nodes far from the wall screened by a bound, the iteration-matrix inverses
cached by step size with the geometric tangent refreshed by age, AXPY loops instead of BLAS calls where the
call overhead dominated, and a contact step of 0.25 ms instead of 0.1 ms (36 % fewer steps; the ensemble
of docs/validation.md's convergence cases and the table below show no change of the statistics). Memory: the
study model and the command compute NumPy outputs and build an xarray Dataset only when one is written;
the reduced coordinates are kept only when asked.

Regression check: the QoIs of the convergence study's mesh cases (5 s) with this kernel, against the
earlier kernel of commit 5f712a1 (`benchmarks/reference/convergence_issue8.json`), beside the change
that a 10x tighter Newton tolerance makes with this kernel (the trajectories are chaotic: two runs that
differ by the tolerance are two samples of the same dynamics). The mean impact speed of the reference was
interpolated between the ends of the entry step; it is now measured from the free flight (commit f5877ed).

| elements | quantity | reference | this kernel | change | tol 1e-7 | change |
|---|---|---|---|---|---|---|
{regression(cases)}

Single trajectories are one sample each; the same comparison as means over five trajectories (250
elements, window 1-5 s, mu_fs perturbed by 1e-3 relative from one trajectory to the next), with the
standard error of each mean, for the earlier step control (commit 5f712a1), this kernel, and this kernel with a
10x tighter tolerance:

{ensemble_table(ens)}"""
    print(body)
    if not a.no_write:
        doc = update_section("Nonlinear simulation", body)
        # the section of the first kernel (issue 3), superseded by this one
        text = re.sub(r"^## Nonlinear simulation \(issue 3\)\n.*?(?=^## |\Z)", "", doc.read_text(), flags=re.S | re.M)
        doc.write_text(text)
        print("written to", doc)


if __name__ == "__main__":
    main()
