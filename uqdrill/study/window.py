"""The window of a drillstring study as a measured setting (``uqdrill window STUDY.py``, issue 18).

    from uqdrill.study import load_study
    from uqdrill.study.window import check_window, write_check
    res = check_window(load_study("studies/quick.py"), t_end=30.0, twins=4)
    write_check(res, "results/quick.window.json")      # + .csv and .png beside it

A **pilot** of input points from the study's own distribution (:func:`pilot_points`): the median
point (every uniform 0.5, through the study's inverse transform), ``samples`` points drawn from the
stream ``SeedSequence(seed, spawn_key=(WINDOW_SPAWN_KEY,))`` and, with ``corners``, the corners of
the support (the bounds of an input with a bounded support; the 1 % / 99 % quantiles of one with an
unbounded tail, e.g. a Gamma, whose lower bound 0 is no operating point; at most 3 inputs).
Design variables sit at the centre of their bounds. Each point runs ``twins`` long trajectories
[0, t_end] with the study's simulation settings (transient 0 and no snapshots), twin k of point p
perturbed as a row of ``Study(replicates=R)``: mu_fs x (1 + 1e-9 u), u the first draw of its stream
``SeedSequence(seed, spawn_key=(WINDOW_SPAWN_KEY, p, k))`` (:data:`~uqdrill.study.spec.DRILLSTRING_PERTURBATION`,
the same :class:`~uqdrill.study.adapters.PerturbedDrillstring`). The trajectories are fanned out
on the study's Dask machinery (:func:`uqdrill.study.cluster.connect`: a LocalCluster by default,
``scheduler="synchronous"`` in this process), one task per trajectory.

The series of each run on its output grid (:func:`trajectory_series`) give the quantities of
:data:`QUANTITIES` as functions of time averages; :func:`uqdrill.stats.windowcheck.analyse` does the
rest. Quantities not covered: the extremes (stick_slip_severity, max_impact_speed,
max_lateral_displacement) grow with the window by definition; impact_speed_p90 is a percentile,
n_shocks a total (shock_rate is its rate); energy_error and the ``_se`` / ``_tau`` are diagnostics.
"""

from __future__ import annotations

import datetime as _dt
import itertools
import json
import math
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from uqdrill.report.window import default_check_path  # noqa: F401  (where the report looks for the check)
from uqdrill.stats.windowcheck import NOISE_SOURCES, WindowCheck, WindowQuantity, analyse

from .options import WINDOW_SAMPLES, WINDOW_T_END, WINDOW_TWINS

__all__ = ["QUANTITIES", "check_window", "pilot_points", "trajectory_series", "write_check", "default_check_path",
           "format_table", "figure", "match_record", "WINDOW_SPAWN_KEY", "DEFAULT_T_END", "DEFAULT_TWINS"]

#: first spawn key of the pilot's streams (realisation i of a study uses (i,), its replicates (i, r))
WINDOW_SPAWN_KEY = 18
DEFAULT_T_END = WINDOW_T_END
DEFAULT_TWINS = WINDOW_TWINS
DEFAULT_SAMPLES = WINDOW_SAMPLES
MAX_CORNER_INPUTS = 3
#: the quantities the check covers: name -> (kind, series of trajectory_series, units)
QUANTITIES = {q.name: q for q in (
    WindowQuantity("rop", "mean", ("bit_velocity",), "m/s"),
    WindowQuantity("mean_weight_on_bit", "mean", ("weight_on_bit",), "N"),
    WindowQuantity("mean_torque_on_bit", "mean", ("torque_on_bit",), "N m"),
    WindowQuantity("shock_rate", "mean", ("episode_rate",), "1/s"),
    WindowQuantity("stick_fraction", "mean", ("stick",), "1"),
    WindowQuantity("axial_efficiency", "ratio", ("axial_power", "input_power", "net_input_power"), "1"),
    WindowQuantity("efficiency", "ratio", ("bit_power", "input_power", "net_input_power"), "1"),
    WindowQuantity("mean_impact_speed", "ratio", ("impact_speed_rate", "episode_rate"), "m/s"),
    WindowQuantity("bit_speed_cov", "cov", ("bit_rotation_speed",), "1"),
)}


def trajectory_series(out, stick_speed: float) -> dict[str, np.ndarray]:
    """The interval series (interval i = [t_i, t_i+1) of the output grid) of one run's ``SimulationOutputs``:
    the bit velocity (u(t_i+1) - u(t_i)) / dt, weight / torque on bit and bit rotation speed at t_i, the
    stick indicator, the powers per interval (input, input net of the stored mechanical energy, bit,
    axial by the trapezoidal rule) and the episodes (count and entry-speed sum per interval / dt). Their
    window means are the simulation's quantities on that window (docs/time-averages.md)."""
    t = np.asarray(out["time"], dtype=float)
    dt = float(t[1] - t[0])
    n = t.size - 1
    k = np.clip(np.floor(np.asarray(out["episode_time"]) / dt + 1e-9).astype(np.int64), 0, n - 1)
    pa = np.asarray(out["weight_on_bit"]) * np.asarray(out["bit_velocity"])
    d = lambda name: np.diff(np.asarray(out[name], dtype=float)) / dt  # noqa: E731
    x = np.asarray(out["bit_rotation_speed"], dtype=float)[:-1]
    return {
        "bit_velocity": d("bit_displacement"),
        "weight_on_bit": np.asarray(out["weight_on_bit"], dtype=float)[:-1],
        "torque_on_bit": np.asarray(out["torque_on_bit"], dtype=float)[:-1],
        "bit_rotation_speed": x,
        "stick": (np.abs(x) < stick_speed).astype(float),
        "input_power": d("energy_injected"),
        "net_input_power": d("energy_injected") - d("energy_mechanical"),
        "bit_power": d("energy_bit"),
        "axial_power": 0.5 * (pa[1:] + pa[:-1]),
        "episode_rate": np.bincount(k, minlength=n)[:n] / dt,
        "impact_speed_rate": np.bincount(k, weights=np.asarray(out["episode_speed"]), minlength=n)[:n] / dt,
    }


# ------------------------------------------------------------------ the pilot
def pilot_points(study, samples: int = DEFAULT_SAMPLES, corners: bool = False) -> list[dict[str, Any]]:
    """The pilot's input points: [{"label", "values": {name: value}}] (module docstring)."""
    names = list(study.input_names)
    d = len(names)
    us, labels = [np.full(d, 0.5)], ["median"]
    rng = np.random.default_rng(np.random.SeedSequence(study.seed, spawn_key=(WINDOW_SPAWN_KEY,)))
    for j in range(samples):
        us.append(rng.random(d))
        labels.append(f"sample {j + 1}")
    if corners and d:
        if d > MAX_CORNER_INPUTS:
            raise ValueError(f"--corners: the study has {d} random inputs; corners are run for at most "
                             f"{MAX_CORNER_INPUTS} (2^{MAX_CORNER_INPUTS} points); use --samples instead")
        sup = study.supports()
        for c in itertools.product((0, 1), repeat=d):
            bounded = [math.isfinite(sup[i][0]) and math.isfinite(sup[i][1]) for i in range(d)]
            us.append(np.array([(float(b) if bounded[i] else (0.01, 0.99)[b]) for i, b in enumerate(c)]))
            labels.append("corner " + "".join("-+"[b] for b in c))
    vals = study.inv(np.array(us)) if d else np.zeros((len(us), 0))
    study.adapter.check_sample(names, vals, 0)
    design = {k: 0.5 * (lo + hi) for k, (lo, hi) in (study.design or {}).items()}
    return [{"label": lab, "values": {**{k: float(v) for k, v in zip(names, row)}, **design}}
            for lab, row in zip(labels, vals)]


_MODELS: dict[str, Any] = {}


def _trajectory(adapter, settings: dict, values: dict, seed: int, p: int, k: int) -> dict[str, Any]:
    """One twin trajectory (runs on a worker): its interval series, quantities and wall time."""
    import dataclasses
    import pickle
    import hashlib

    from .adapters import PerturbedDrillstring
    from .spec import DRILLSTRING_PERTURBATION

    key = hashlib.sha256(pickle.dumps(adapter)).hexdigest()
    if key not in _MODELS:
        model, _ = adapter.build()
        _MODELS.clear()
        _MODELS[key] = model.model if isinstance(model, PerturbedDrillstring) else model
    model = _MODELS[key]
    s = adapter.face.settings(settings)
    # twin k of point p: its perturbation from its own stream; what the model draws (the germ of the
    # random reduced matrices under model uncertainty) from the point's stream, shared by its twins,
    # so that the twins differ by the perturbation alone, as the replicates of a study do
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(WINDOW_SPAWN_KEY, p, k)))
    point_rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(WINDOW_SPAWN_KEY, p)))
    pert = PerturbedDrillstring(model, model.base, DRILLSTRING_PERTURBATION)
    v = pert.perturbed(values, rng)
    t0 = time.perf_counter()
    out = model.outputs(v, point_rng, settings=dataclasses.replace(s, snapshot_times=()))
    return {"p": p, "k": k, "series": trajectory_series(out, s.stick_speed), "dt": s.output_interval,
            "seconds": time.perf_counter() - t0, "mu_fs": v.get(DRILLSTRING_PERTURBATION["parameter"])}


def match_record(study) -> dict[str, Any]:
    """What a window check holds of its study, compared by the report to refuse a stale check
    (:func:`uqdrill.report.window.match_record` of ``study.to_dict()``)."""
    from uqdrill.report.window import match_record as record

    return record(study.to_dict())


def default_t_end(study_t_end: float) -> float:
    """The long run's length when none is given: DEFAULT_T_END, or 1.5 x the study's t_end (whole seconds)
    for a study whose window ends later (its bias is judged against a window that goes on past it)."""
    return max(DEFAULT_T_END, float(math.ceil(1.5 * study_t_end)))


def check_window(study, *, t_end: float | None = None, twins: int = DEFAULT_TWINS, samples: int = DEFAULT_SAMPLES,
                 corners: bool = False, qois: Sequence[str] | None = None, target: float | None = None,
                 tolerance: float | None = None, windows: Sequence[Sequence[float]] | None = None,
                 n_elements: int | None = None, level: float = 0.95, noise: str | None = None, scheduler=None, cluster: str | None = None,
                 workers: int | None = None, keep_series: bool = False, echo=print) -> WindowCheck:
    """Run the pilot of a drillstring study and check its window [transient, t_end] (module docstring).

    ``windows``: further windows to judge beside the study's own; ``n_elements``: another mesh for
    the pilot (stated in the result); ``keep_series``: keep the (P, K, n) interval series in
    ``result.series`` (to judge more windows with :func:`uqdrill.stats.windowcheck.analyse`). Bad
    options raise ValueError before any work."""
    if not study.is_drillstring:
        raise ValueError("the window check runs the drillstring model (Study(model=None)); this study has a custom "
                         "model: feed its series to uqdrill.stats.windowcheck.analyse")
    names = list(QUANTITIES) if not qois else list(qois)
    bad = [q for q in names if q not in QUANTITIES]
    if bad:
        raise ValueError(f"--qoi {', '.join(bad)}: not covered by the window check; allowed: {', '.join(QUANTITIES)}")
    if isinstance(twins, bool) or not isinstance(twins, int) or twins < 1:
        raise ValueError(f"--twins {twins!r}: must be an integer >= 1 (2 or more for twin intervals)")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 0:
        raise ValueError(f"--samples {samples!r}: must be an integer >= 0 (random pilot points beside the median)")
    face = study.adapter.face  # the drillstring's study face: its settings
    s = face.settings(study.simulation)
    own = (float(s.transient), float(s.t_end))
    if t_end is None:
        t_end = default_t_end(s.t_end)
    if not (isinstance(t_end, (int, float)) and math.isfinite(t_end) and t_end > s.t_end):
        raise ValueError(f"--t-end {t_end!r}: must be longer than the study's window [{own[0]:g}, {own[1]:g}] s "
                         f"(t_end > {s.t_end:g} s)")
    if noise not in (None, *NOISE_SOURCES) or (noise == "twins" and twins < 2):
        raise ValueError(f"--noise {noise}: one of {', '.join(NOISE_SOURCES)} ('twins' needs --twins >= 2)")
    for t in (target, tolerance):
        if t is not None and not 0 < t < 1:
            raise ValueError(f"--target / --tolerance {t!r}: a relative value in (0, 1)")
    wins = [own] + [tuple(map(float, w)) for w in (windows or [])]
    for a, b in wins[1:]:
        if not 0 <= a < b <= t_end:
            raise ValueError(f"--window {a:g},{b:g}: must satisfy 0 <= start < end <= --t-end = {t_end:g} s")
    sim = {**s.to_dict(), "t_end": float(t_end), "transient": 0.0, "series_interval": None, "snapshot_times": []}
    if n_elements is not None:
        sim["n_elements"] = int(n_elements)
    face.settings(sim)  # the long settings are valid before any work
    adapter = study.adapter
    if n_elements is not None:
        from .adapters import DrillstringAdapter

        adapter = DrillstringAdapter(study.base, {**dict(study.simulation), "n_elements": int(n_elements)},
                                     study.adapter.preset, study.adapter.model_uncertainty)
    pts = pilot_points(study, samples, corners)
    jobs = [(p, k) for p in range(len(pts)) for k in range(twins)]
    from .cluster import connect, machine_workers

    if scheduler is None and cluster is None and workers is None:
        workers = max(1, min(machine_workers(), len(jobs)))
    t0 = time.perf_counter()
    results: list[dict[str, Any]] = []
    with connect(scheduler, cluster, workers) as (client, desc):
        echo(f"window check of {study.name!r}: {len(pts)} point(s) x {twins} twin(s), [0, {t_end:g}] s, "
             f"{sim['n_elements']} elements, on {desc}")
        if client is None:
            for p, k in jobs:
                results.append(_trajectory(adapter, sim, pts[p]["values"], study.seed, p, k))
                echo(f"  point {p} ({pts[p]['label']}) twin {k}: {results[-1]['seconds']:.1f} s")
        else:
            from distributed import as_completed

            futs = [client.submit(_trajectory, adapter, sim, pts[p]["values"], study.seed, p, k, pure=False)
                    for p, k in jobs]
            for f in as_completed(futs):
                r = f.result()
                results.append(r)
                echo(f"  point {r['p']} ({pts[r['p']]['label']}) twin {r['k']}: {r['seconds']:.1f} s")
    results.sort(key=lambda r: (r["p"], r["k"]))
    keys = results[0]["series"].keys()
    series = {name: np.stack([r["series"][name] for r in results]).reshape(len(pts), twins, -1) for name in keys}
    for p, pt in enumerate(pts):
        pt["mu_fs_twins"] = [r["mu_fs"] for r in results if r["p"] == p]
    from uqdrill.provenance import machine
    from uqdrill.version import __version__

    settings = {"study": study.name, "study_file": study.source_file, "study_window": list(own), "t_end": float(t_end),
                "n_elements": int(sim["n_elements"]), "samples": samples, "corners": bool(corners),
                "perturbation": "mu_fs x (1 + 1e-9 u), u uniform on [-1, 1), the first draw of SeedSequence(seed, "
                                f"spawn_key=({WINDOW_SPAWN_KEY}, point, twin)): as Study(replicates=R)",
                "target": target, "tolerance": tolerance, "match": match_record(study),
                "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"), "machine": machine(),
                "uqdrill_version": __version__, "wall_seconds": time.perf_counter() - t0,
                "cpu_seconds_per_run": float(np.mean([r["seconds"] for r in results]))}
    res = analyse(series, results[0]["dt"], [QUANTITIES[q] for q in names], wins, target=target,
                  tolerance=tolerance, level=level, noise=noise, settings=settings, points=pts)
    res.series = series if keep_series else None
    return res


# ------------------------------------------------------------------ output
def _pct(x: float) -> str:
    return "nan" if not np.isfinite(x) else f"{100 * x:+.2f} %"


def format_table(res: WindowCheck) -> str:
    """The printed table: one line per quantity (spin-up, long window, noise, required window, bias)."""
    a, b = res.settings["windows"][0]
    head = (f"{'quantity':<20} {'spin-up s':>9} {'long mean':>11} {'within se':>9} {'twin sd':>8} {'tau s':>8} "
            f"{'needed s':>9}  bias of [{a:g}, {b:g}] s (± se)   verdict")
    lines = [head]
    for r in res.rows:
        w = r["windows"][0]
        lines.append(f"{r['quantity']:<20} {r['spin_up']:>9.2f} {r['long_mean']:>11.4g} {100 * r['long_rel_se']:>7.2f} % "
                     f"{100 * r['long_twin_rel_sd']:>6.2f} % {r['tau_int']:>8.3g} {r['required_window']:>9.3g}  "
                     f"{_pct(w['rel_bias']):>9} (± {100 * w['rel_se']:.2f} %)   "
                     f"{'FAILS' if w['fails'] else 'ok'} (tolerance {100 * w['tolerance']:g} %)")
    for j, (a, b) in enumerate(res.settings["windows"][1:], start=1):  # the other windows judged (--window, nested)
        lines.append(f"bias of [{a:g}, {b:g}] s: " + "; ".join(
            f"{r['quantity']} {_pct(r['windows'][j]['rel_bias'])} (± {100 * r['windows'][j]['rel_se']:.2f} %)"
            f"{' FAILS' if r['windows'][j]['fails'] else ''}" for r in res.rows))
    rec = res.recommended
    lines.append(f"(needed window from the {res.settings.get('noise')} noise estimate; within: the integrated "
                 "autocorrelation time of each trajectory, twins: their spread)")
    lines.append(f"recommended window: [{rec['start']:.2f}, {rec['end']:.2f}] s (spin-up {rec['start']:.2f} s, then "
                 f"{rec['length']:.3g} s)" + ("" if rec["within_run"] else
                                              f"; longer than the pilot's {res.settings['t_run']:g} s: not verified"))
    return "\n".join(lines)


def figure(res: WindowCheck, path: str | Path, dpi: int = 80) -> Path:
    """Running averages from each quantity's spin-up (twin means, ± 2 se bands), the study's window
    shaded with its average, the recommended spin-up marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(res.rows)
    cols = min(3, n)
    fig, axes = plt.subplots(-(-n // cols), cols, figsize=(4.2 * cols, 3.0 * -(-n // cols)), squeeze=False)
    a, b = res.settings["windows"][0]
    for ax, r in zip(axes.ravel(), res.rows):
        run = res.running[r["quantity"]]
        for p, c in enumerate(run["points"]):
            t, m, se = (np.asarray(c[k]) for k in ("time", "mean", "se"))
            line, = ax.plot(t, m, lw=1.2, label=res.points[p]["label"] if res.points else f"point {p}")
            ax.fill_between(t, m - 2 * se, m + 2 * se, color=line.get_color(), alpha=0.2, lw=0)
        ax.axvspan(a, b, color="0.85", zorder=0)
        ax.hlines([r["windows"][0]["short_mean"]], a, b, colors="k", lw=2)
        # the scale of the settled curves and the study's average (the first samples' band is wide)
        t_min = run["start"] + 0.1 * (res.settings["t_run"] - run["start"])  # past the first tenth of the window
        vals = [v for c in run["points"] for t, v in zip(c["time"], c["mean"]) if t >= t_min]
        vals += [r["windows"][0]["short_mean"]]
        vals = [v for v in vals if v is not None and np.isfinite(v)]
        if vals:
            lo, hi = min(vals), max(vals)
            pad = 0.25 * (hi - lo) or 0.05 * abs(hi) or 1.0
            ax.set_ylim(lo - pad, hi + pad)
        ax.axvline(res.recommended["start"], color="r", ls="--", lw=1)
        ax.set_title(f"{r['quantity']} ({r['units']})", fontsize=9)
        ax.set_xlabel("end of the window [s]", fontsize=8)
        ax.set_xlim(0, res.settings["t_run"])
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    axes.ravel()[0].legend(fontsize=7)
    fig.suptitle(f"window check of {res.settings.get('study', '')}: running averages from the spin-up (± 2 se); grey: "
                 f"the study's window [{a:g}, {b:g}] s and its average; red: recommended spin-up", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return Path(path)


def write_check(res: WindowCheck, path: str | Path, *, with_figure: bool = True) -> list[Path]:
    """Write the check as JSON at ``path``, its table as CSV and its figure as PNG beside it."""
    import pandas as pd

    from uqdrill.report.summary import clean_json

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = res.to_dict()
    doc["running"] = res.running
    path.write_text(json.dumps(clean_json(doc), indent=1))
    rows = [{"quantity": r["quantity"], "units": r["units"], "spin_up_s": r["spin_up"], "long_start_s": r["long_window"][0],
             "long_end_s": r["long_window"][1], "long_mean": r["long_mean"], "long_rel_se": r["long_rel_se"],
             "long_twin_rel_sd": r["long_twin_rel_sd"], "tau_int_s": r["tau_int"], "required_window_s": r["required_window"],
             **{f"{k}_{i}": (w[k] if k != "window" else f"[{w['window'][0]:g}, {w['window'][1]:g}]")
                for i, w in enumerate(r["windows"]) for k in ("window", "rel_bias", "rel_se", "fails")}}
            for r in res.rows]
    csv = path.with_suffix(".csv")
    pd.DataFrame(rows).to_csv(csv, index=False)
    out = [path, csv]
    if with_figure:
        out.append(figure(res, path.with_suffix(".png")))
    return out
