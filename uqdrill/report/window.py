"""The window warning of a report: is the study's window [transient, t_end] past the spin-up? (issue 18)

A drillstring study's report looks for a window check (:mod:`uqdrill.study.window`) in this order:

1. **its own check**, ``<store>.window.json`` next to the store (``uqdrill window STUDY.py`` writes
   it there), used when it was made for the same study settings: :func:`match_record` of the check
   and of the store's study are equal (model, preset, base parameters, every simulation setting,
   the random inputs' distributions, model uncertainty, design). Otherwise it is *stale*: the report
   says which settings differ and does not use it;
2. **the packaged reference** ``uqdrill/report/data/window_reference.json`` (written by
   ``benchmarks/window_reference.py``: studies/quick.py's pilot, 40 elements, [0, 30] s), used
   when the study runs the drillstring with the same preset and base parameters, no model
   uncertainty, the same simulation settings apart from :data:`FREE_SETTINGS`, and a window
   [transient, t_end] equal (to 1e-9 s) to one the reference judged. A different mesh or other
   random inputs are stated in each warning line.

A window **fails** for a quantity when its relative bias against the long window exceeds the tolerance
(1 % rop and mean_weight_on_bit, 3 % otherwise) and its interval excludes 0; each failure is a
warning line: ``window [0.5, 2] s is biased by -16 % for rop against [5.2, 30] s ...``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

__all__ = ["match_record", "window_summary", "window_lines", "window_html", "load_reference", "default_check_path",
           "FREE_SETTINGS", "DRILLSTRING"]

DRILLSTRING = "uqdrill.model.DrillstringModel"  #: = uqdrill.physics.face.MODEL_NAME (no physics imported here)
#: simulation settings the packaged reference may differ in: the window (matched on its own), the mesh
#: (stated in the warning) and settings that do not change the trajectory
FREE_SETTINGS = ("t_end", "transient", "n_elements", "series_interval", "snapshot_times", "keep_modal_coordinates",
                 "energy_bound")
WINDOW_MATCH = 1e-9  #: [s] a study window equals a judged window to this


def match_record(study: Mapping[str, Any]) -> dict[str, Any]:
    """The settings a window check is valid for, from a serialised Study (``Study.to_dict()``, the
    store's ``uqdrill_study``): the simulation settings with their defaults filled in, but for the
    solver settings of the step control's cost (`uqdrill.physics.integrate.solver.COST_ONLY_SETTINGS`)."""
    from uqdrill.physics import face  # the drillstring's study face: the settings' normal form
    from uqdrill.physics.integrate.solver import COST_ONLY_SETTINGS

    sim = face.settings(study.get("simulation") or {}).to_dict()
    # without the solver settings of the step control's cost only (the checks recorded before them lack them)
    sim["solver"] = {k: v for k, v in sim["solver"].items() if k not in COST_ONLY_SETTINGS}
    return {"model": study.get("model"), "preset": study.get("preset"), "base": dict(study.get("base") or {}),
            "simulation": sim, "random": [c.get("distribution") for c in study.get("random") or []],
            "model_uncertainty": study.get("model_uncertainty") or None, "design": study.get("design") or None}


def default_check_path(store: str | Path) -> Path:
    """``results/quick.zarr`` -> ``results/quick.window.json``: where ``uqdrill window`` writes a study's
    check and where its report looks for it."""
    p = Path(store)
    stem = p.name[: -len(".zarr")] if p.name.endswith(".zarr") else p.name
    return p.with_name(f"{stem}.window.json")


def load_reference() -> dict[str, Any] | None:
    """The packaged reference check (None when the package has none)."""
    from importlib import resources

    f = resources.files("uqdrill.report").joinpath("data", "window_reference.json")
    try:
        return json.loads(f.read_text())
    except (FileNotFoundError, OSError):
        return None


def _differ(a: Mapping[str, Any], b: Mapping[str, Any], skip=()) -> list[str]:
    out = []
    for k in sorted(set(a) | set(b)):
        if k in skip:
            continue
        if k == "simulation":
            out += [f"simulation.{s}" for s in _differ(a.get(k) or {}, b.get(k) or {}, skip=FREE_SETTINGS if skip else ())]
        elif json.dumps(a.get(k), sort_keys=True) != json.dumps(b.get(k), sort_keys=True):
            out.append(k)
    return out


def _judged(check: Mapping[str, Any], window) -> int | None:
    for i, w in enumerate(check["settings"]["windows"]):
        if abs(w[0] - window[0]) <= WINDOW_MATCH and abs(w[1] - window[1]) <= WINDOW_MATCH:
            return i
    return None


def window_lines(check: Mapping[str, Any], index: int, source: str, caveats: list[str]) -> dict[str, Any]:
    """The warning lines of window ``index`` of a check (one per failing quantity) and a closing line."""
    a, b = check["settings"]["windows"][index]
    lvl = 100 * check["settings"].get("level", 0.95)
    tail = f"; {source}" + "".join(f"; {c}" for c in caveats)
    fails, worst = [], None
    for r in check["quantities"]:
        w = r["windows"][index]
        lw = r["long_window"]
        if worst is None or abs(w["rel_bias"]) > abs(worst[1]["rel_bias"]):
            worst = (r["quantity"], w)
        if w["fails"]:
            fails.append(f"window [{a:g}, {b:g}] s is biased by {100 * w['rel_bias']:+.2g} % for {r['quantity']} "
                         f"against [{lw[0]:.3g}, {lw[1]:g}] s ({lvl:g} % interval [{100 * w['rel_low']:+.3g}, "
                         f"{100 * w['rel_high']:+.3g}] %, tolerance {100 * w['tolerance']:g} %{tail})")
    rec = check["recommended"]
    closing = (f"window check: {len(fails)} of {len(check['quantities'])} quantities fail on [{a:g}, {b:g}] s"
               + (f" (largest bias {100 * worst[1]['rel_bias']:+.2g} % for {worst[0]})" if worst else "")
               + f"; recommended window [{rec['start']:.3g}, {rec['end']:.3g}] s"
               + ("" if rec.get("within_run", True) else " (longer than the check's run: not verified)") + tail)
    verdicts = {r["quantity"]: {"rel_bias": r["windows"][index]["rel_bias"], "rel_low": r["windows"][index]["rel_low"],
                                "rel_high": r["windows"][index]["rel_high"],
                                "tolerance": r["windows"][index]["tolerance"], "fails": bool(r["windows"][index]["fails"]),
                                "long_window": list(r["long_window"])}
                for r in check["quantities"]}
    return {"window": [a, b], "warnings": fails, "line": closing,
            "failures": [r["quantity"] for r in check["quantities"] if r["windows"][index]["fails"]],
            "verdicts": verdicts}


def window_summary(ds, store: str | Path = "") -> dict[str, Any] | None:
    """The window warnings of a drillstring store (None for another model): ``source``, ``warnings``
    (one line per failing quantity), ``line`` (the verdict), ``notes`` (a stale check, no check)."""
    from uqdrill.store.reader import study_definition

    study = study_definition(ds)
    if study.get("model") != DRILLSTRING or not study.get("simulation"):
        return None
    mine = match_record(study)
    sim = mine["simulation"]
    window = (float(sim["transient"]), float(sim["t_end"]))
    notes: list[str] = []
    if store:
        path = default_check_path(store)
        if path.is_file():
            check = json.loads(path.read_text())
            diff = _differ(check["settings"].get("match") or {}, mine)
            idx = _judged(check, window)
            if not diff and idx is not None:
                s = check["settings"]
                src = (f"window check {path.name} of {s['date'][:10]} ({len(check['points'])} points x {s['twins']} "
                       f"twins, [0, {s['t_end']:g}] s)")
                return {"source": str(path), **window_lines(check, idx, src, []), "notes": notes}
            notes.append(f"the window check {path} is stale: made for other settings ({', '.join(diff) or 'window'} "
                         "differ); run uqdrill window again")
    ref = load_reference()
    if ref is not None:
        theirs = ref["settings"]["match"]
        diff = _differ(theirs, mine, skip=("random", "model_uncertainty"))
        idx = _judged(ref, window)
        if not diff and not mine["model_uncertainty"] and idx is not None:
            s = ref["settings"]
            caveats = []
            if s["n_elements"] != sim["n_elements"]:
                caveats.append(f"reference mesh {s['n_elements']} elements, this study {sim['n_elements']}")
            if theirs["random"] != mine["random"]:
                caveats.append(f"reference pilot points from {s['study']}'s distribution, not this study's")
            src = (f"packaged reference check ({s.get('script', 'benchmarks/window_reference.py')}, {s['date'][:10]}, "
                   f"{s['n_elements']} elements, {len(ref['points'])} points x {s['twins']} twins)")
            return {"source": "packaged reference", **window_lines(ref, idx, src, caveats), "notes": notes}
        why = (", ".join(diff) + " differ" if diff else "model uncertainty" if mine["model_uncertainty"]
               else f"window [{window[0]:g}, {window[1]:g}] s not among its windows")
        notes.append(f"the packaged window reference does not apply ({why})")
    notes.append(f"the window [{window[0]:g}, {window[1]:g}] s is not checked: run uqdrill window STUDY.py "
                 "(docs/time-averages.md)")
    return {"source": None, "window": list(window), "warnings": [], "line": notes[-1], "failures": [], "verdicts": {},
            "notes": notes}


def window_html(w: Mapping[str, Any] | None) -> str:
    """The warning lines for the report page (empty without a summary)."""
    import html

    if not w:
        return ""
    out = "".join(f"<p class='verdict warn window-warning'>{html.escape(x)}</p>" for x in w.get("warnings", []))
    out += f"<p class='verdict window'>{html.escape(w['line'])}</p>"
    out += "".join(f"<p class='meta window'>{html.escape(n)}</p>" for n in w.get("notes", []) if n != w["line"])
    return out
