"""Monte Carlo statistics and convergence report of a study store.

``build_report(store)`` writes ``report.html`` (self-contained, figures as
base64 PNG), ``summary.json`` and ``summary.csv`` into ``<store>_report/``
next to the store (``results/quick.zarr`` -> ``results/quick_report/``).
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
from typing import Any, Iterable, Mapping

__all__ = ["build_report", "default_out_dir", "summarize"]



def default_out_dir(store: str | Path) -> Path:
    """``<store>_report`` next to the store, without the ``.zarr`` suffix."""
    p = Path(store).resolve() if str(store) not in ("", ".") else Path.cwd()
    stem = p.name[: -len(".zarr")] if p.name.endswith(".zarr") else p.name
    return p.with_name(f"{stem}_report")


def _errors(ds, top: int = 10) -> list[dict[str, Any]]:
    from uqdrill.store.reader import failure_messages
    from uqdrill.store.reader import group_messages

    # the runner writes "Type: message" first, then a shortened traceback; messages that differ only
    # by numbers are one group (as in `uqdrill run` and `uqdrill status`)
    return group_messages(failure_messages(ds), top=top)


def _code_changes(runs) -> list[dict[str, Any]]:
    from uqdrill.store.status import code_changes

    return code_changes(runs)


def _warnings(ds) -> dict[str, Any]:
    """Realisations that finished ok with a warning (e.g. a large energy residual), counted by name."""
    from uqdrill.store.reader import warning_messages

    msgs = warning_messages(ds)
    by_name: dict[str, int] = {}
    example: dict[str, str] = {}
    for m in msgs:
        for line in m.splitlines():
            name = line.split(":", 1)[0].strip() or "warning"
            by_name[name] = by_name.get(name, 0) + 1
            example.setdefault(name, line[:300])
    return {"n_flagged": len(msgs), "by_name": [{"name": k, "count": v, "example": example[k]}
                                                for k, v in sorted(by_name.items(), key=lambda kv: -kv[1])]}


def _stored_thresholds(thresholds: Mapping[str, Iterable[Any]], display: Mapping[str, Any]
                       ) -> tuple[dict[str, list[float]], list[str]]:
    """--threshold values in the stored unit: ``"3m/h"`` converted by pint, a bare number taken as stored
    (SI for the drillstring), with a note when the display unit differs."""
    from uqdrill.units import parse_value

    out: dict[str, list[float]] = {}
    notes = []
    for name, vals in thresholds.items():
        t = display.get(name) or {}
        stored, shown, f = t.get("stored", ""), t.get("units", ""), float(t.get("factor", 1.0))
        for v in vals:
            x = parse_value(v, stored, what=f"--threshold {name}")
            bare = not isinstance(v, str) or _is_number(v)
            if bare and f != 1.0:
                notes.append(f"--threshold {name}={v} is a bare number, read in the stored unit {stored} "
                             f"(= {x * f:.4g} {shown}); write {name}={x * f:.4g}{shown.replace(' ', '*')} to give it "
                             f"in {shown}")
            out.setdefault(name, []).append(x)
    return out, notes


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def summarize(
    ds,
    qois: Iterable[str] | None = None,
    *,
    store: str | Path = "",
    level: float = 0.95,
    target_rel_error: float | None = None,
    thresholds: Mapping[str, Iterable[float]] | None = None,
    bootstrap: bool = True,
    n_resamples: int = 999,
    surrogate: bool | None = None,
    incomplete: str = "drop_tuple",
) -> dict[str, Any]:
    """The report's content as a dict (what summary.json holds).

    ``surrogate``: fit a polynomial chaos expansion per quantity for the sensitivity section
    (None: for saltelli stores only). ``incomplete``: how incomplete pick-freeze tuples are
    treated (:func:`uqdrill.stats.sensitivity.sobol_indices`)."""
    from uqdrill.version import __version__
    from uqdrill import stats as S
    from uqdrill.report.html import rule_note
    from uqdrill.store import reader

    if target_rel_error is None:
        target_rel_error = S.DEFAULT_TARGET_REL_ERROR
    from .sensitivity import sensitivity_summary

    from .optimisation import described_rows, optimisation_summary
    from .units import convert_description, display_table, factor_of, units_of

    names, series = S.check_quantities(ds, list(qois) if qois else None)
    info = S.sampling_info(ds)
    full = ds
    ds = reader.base_rows(ds)  # saltelli stores: moments from the A and B rows
    opt = optimisation_summary(full, level=level, n_bootstrap=min(n_resamples, 200))
    ds = described_rows(ds, opt)  # design stores: the grid point nearest to the optimum
    thresholds = dict(thresholds or {})
    unknown_th = [k for k in thresholds if k not in names]
    if unknown_th:
        raise ValueError(f"--threshold for a quantity not in the report: {', '.join(unknown_th)} "
                         f"(reported quantities: {', '.join(names) or '(none)'})")
    display = display_table(full)
    thresholds, threshold_notes = _stored_thresholds(thresholds, display)
    quantities = {
        n: S.describe(ds, n, level=level, target_rel_error=target_rel_error, thresholds=thresholds.get(n),
                      bootstrap=bootstrap, n_resamples=n_resamples)
        for n in names
    }

    def shown_verdict(n, d):  # the verdict's numbers in the display unit
        return S.verdict(convert_description(d, units_of(display, n), factor_of(display, n)),
                         target_rel_error=target_rel_error)

    for n, d in quantities.items():
        d["verdict"] = shown_verdict(n, d)
    salt = reader.saltelli_info(full)
    if salt is not None:
        k = salt["tuple_size"]
        for qn, d in quantities.items():
            if salt["base"] == "sobol":
                # consecutive Sobol' points are not independent batches (their means vary less than iid)
                d["batch_means"] = None
                d["batch_means_note"] = ("index batches of Sobol' base points are not independent: no batch-means "
                                         "check for this saltelli design")
                d["verdict"] = shown_verdict(qn, d)
            add = d.get("additional_n")
            more = (f"; that is about {-(-add // 2):,} more base points ({-(-add // 2) * k:,} realisations)"
                    if isinstance(add, int) and add > 0 else "")
            d["verdict"] += f" [moments from the A and B rows of the saltelli design, 2 per base point of {k}{more}]"
    if opt and "describe_point" in opt:
        d_pt = opt["points"][opt["describe_point"]]
        at = ", ".join(f"{k} = {d_pt[k] * factor_of(display, k):.4g} {units_of(display, k)}".rstrip()
                       for k in opt["variables"])
        for d in quantities.values():
            d["verdict"] += f" [at the design point nearest to the optimum: {at}]"
    from .intrinsic import intrinsic_summary

    intrinsic = intrinsic_summary(full, names, level=level, n_resamples=n_resamples)
    if intrinsic is not None:
        R = intrinsic["replicates"]
        for d in quantities.values():
            d["verdict"] += (f" [R = {R} trajectories per input sample: this interval treats the rows as independent, "
                             "which understates it when the inputs matter; the interval over the input samples is "
                             "intrinsic.quantities.<name>.mean_by_sample in summary.json]")
    made_by = reader.provenance(ds)
    from .window import window_summary

    window = window_summary(full, store)
    return {
        "store": str(store),
        "generated": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "uqdrill_version_report": __version__,
        "uqdrill_version_store": made_by["version"],
        "study_hash": made_by["study_hash"],
        "seed": made_by["seed"],
        "study": S.study_definition(ds),
        "model_uncertainty": reader.model_uncertainty(ds),
        "sampling": {"rule": info["rule"], "qmc": info["qmc"], "n_replicates": info["n_replicates"],
                     "note": rule_note(info["rule"], info["n_replicates"], n_resamples)},
        "accounting": S.accounting(full),
        "errors": _errors(full),
        "warnings": _warnings(full),
        "runs": reader.run_records(ds),
        "machines": reader.machines(full),
        "code_changes": _code_changes(reader.run_records(ds)),
        "stopping": reader.stopping_checks(ds),
        "level": level,
        "target_rel_error": target_rel_error,
        "inputs": S.input_names(ds),
        "quantities": quantities,
        "series": {n: S.describe_series(ds, n) for n in series},
        "sensitivity": sensitivity_summary(ds if opt else full, names, level=level, n_resamples=n_resamples,
                                           surrogate=surrogate, incomplete=incomplete),
        "optimisation": opt,
        "display_units": display,
        "descriptions": {n: str(full[n].attrs["description"]) for n in [*names, *series]
                         if n in full.variables and full[n].attrs.get("description")},
        "threshold_notes": threshold_notes,
        **({"intrinsic": intrinsic} if intrinsic is not None else {}),
        **({"window": window} if window is not None else {}),
    }


def build_report(
    store: str | Path,
    out: str | Path | None = None,
    qois: Iterable[str] | None = None,
    *,
    level: float = 0.95,
    target_rel_error: float | None = None,
    thresholds: Mapping[str, Iterable[float]] | None = None,
    bootstrap: bool = True,
    n_resamples: int = 999,
    dpi: int = 80,
    surrogate: bool | None = None,
    incomplete: str = "drop_tuple",
) -> dict[str, Any]:
    """Write report.html, summary.json and summary.csv; returns {"out", "html", "json", "csv", "summary"}.

    ``qois`` selects scalar quantities and/or kept series by name (default:
    all). Raises FileNotFoundError for a missing store and ValueError for an
    unknown quantity (naming the available ones).
    """
    from uqdrill import stats as S

    from . import figures as F
    from .html import render_html
    from .summary import json_text, summary_table, write_files

    from uqdrill.store import reader

    from .sensitivity import sensitivity_figures

    full = S.load_columns(S.open_store(store))  # 1-d columns once in memory; series stay lazy
    summary = summarize(full, qois, store=store, level=level, target_rel_error=target_rel_error,
                        thresholds=thresholds, bootstrap=bootstrap, n_resamples=n_resamples, surrogate=surrogate,
                        incomplete=incomplete)
    from .optimisation import described_rows, optimisation_figures

    from .units import convert_description, to_display

    table = summary.get("display_units") or {}
    ds = to_display(described_rows(reader.base_rows(full), summary.get("optimisation")), table)

    def shown(name, d):
        t = table.get(name) or {}
        return convert_description(d, t.get("units", d.get("units", "")), float(t.get("factor", 1.0)))

    figs: dict[str, dict[str, bytes | None]] = {"convergence": {}, "distributions": {}, "sensitivity": {}, "series": {},
                                                "sobol": sensitivity_figures(summary["sensitivity"], dpi=dpi),
                                                "optimisation": optimisation_figures(summary.get("optimisation"),
                                                                                     dpi=dpi)}
    for name, d in summary["quantities"].items():
        d = shown(name, d)
        figs["convergence"][name] = F.convergence_figure(ds, name, d, dpi=dpi)
        figs["distributions"][name] = F.distribution_figure(ds, name, d, dpi=dpi)
        figs["sensitivity"][name] = F.scatter_figure(ds, name, d, dpi=dpi)
    for name in summary["series"]:
        env = S.series_envelope(ds, name, quantiles=(0.05, 0.95), n_examples=5)
        summary["series"][name].update(n_quantile_sample=env.attrs["n_quantile_sample"],
                                       quantiles_exact=env.attrs["quantiles_exact"])
        figs["series"][name] = F.series_figure(ds, name, env, dpi=dpi)
    out_dir = Path(out) if out is not None else default_out_dir(store)
    out_dir.mkdir(parents=True, exist_ok=True)
    html_path = out_dir / "report.html"
    html, js, table = render_html(summary, figs), json_text(summary), summary_table(summary)
    json_path, csv_path = out_dir / "summary.json", out_dir / "summary.csv"
    write_files([(html_path, lambda tmp: tmp.write_text(html, encoding="utf-8")),  # all whole or none at all:
                 (json_path, lambda tmp: tmp.write_text(js, encoding="utf-8")),  # a full disk leaves no
                 (csv_path, lambda tmp: table.to_csv(tmp, index=False))])  # truncated page
    return {"out": out_dir, "html": html_path, "json": json_path, "csv": csv_path, "summary": summary}
