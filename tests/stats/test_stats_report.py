"""`uqdrill report`: every section, valid figures, summary.json / summary.csv fields, CLI errors."""

import base64
import io
import json
import re

import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mpimg  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from uqdrill.cli import main  # noqa: E402
from uqdrill.report import build_report, default_out_dir  # noqa: E402
from uqdrill.report.html import SECTIONS  # noqa: E402


def _strict(text):
    def bad(c):
        raise ValueError(f"non-standard JSON constant {c}")

    return json.loads(text, parse_constant=bad)


@pytest.fixture(scope="module")
def report(known_store, tmp_path_factory):
    out = tmp_path_factory.mktemp("rep")
    rc = main(["report", str(known_store), "--out", str(out), "--n-resamples", "199",
               "--threshold", "rop=3.5", "--threshold", "rop=5"])
    assert rc == 0
    return out


def test_report_writes_the_three_files(report):
    assert {p.name for p in report.iterdir()} >= {"report.html", "summary.json", "summary.csv"}


def test_html_has_every_section_and_is_self_contained(report):
    html = (report / "report.html").read_text()
    # every section that applies to this store (no design variables, no saltelli design, no solver
    # diagnostic: those sections are left out), the answer first
    for sid, title in SECTIONS:
        present = f'<section id="{sid}"><h2>{title}</h2>' in html
        assert present == (sid not in ("optimisation", "sobol", "diagnostics")), sid
    assert html.index('id="answer"') < html.index('id="verdicts"') < html.index('id="study"')
    assert not re.search(r'src="(?!data:)', html)  # nothing to fetch
    for name in ("rop", "n_shocks", "y", "curve"):
        assert name in html
    assert "Spearman" in html and "known to ±" in html and "N<sup>−1/2</sup>" in html


def test_figures_are_valid_pngs(report):
    html = (report / "report.html").read_text()
    imgs = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', html)
    # per scalar quantity: convergence, distribution, scatter; per series: envelope
    assert len(imgs) == 3 * 3 + 1
    for b in imgs:
        raw = base64.b64decode(b, validate=True)
        assert raw[:8] == b"\x89PNG\r\n\x1a\n"
        a = mpimg.imread(io.BytesIO(raw), format="png")
        assert a.ndim == 3 and a.shape[0] > 200 and a.shape[1] > 300
        assert a[..., :3].std() > 0.01  # not blank


def test_summary_json_fields(report, known_store):
    s = _strict((report / "summary.json").read_text())
    assert s["accounting"]["n_ok"] == 2000 and s["accounting"]["n_failed"] == 0
    assert s["study"]["name"] == "known" and s["sampling"]["rule"] == "random"
    assert set(s["quantities"]) == {"rop", "n_shocks", "y"} and set(s["series"]) == {"curve"}
    for name, d in s["quantities"].items():
        for k in ("n", "mean", "std", "ci_low", "ci_high"):
            assert isinstance(d[k], (int, float)), (name, k)
        assert d["ci_low"] < d["mean"] < d["ci_high"] and d["level"] == 0.95
        assert d["verdict"].startswith(name + ": mean known to ±")
    assert [e["threshold"] for e in s["quantities"]["rop"]["exceedance"]] == [3.5, 5.0]
    assert s["quantities"]["n_shocks"]["kind"] == "count" and "pmf" in s["quantities"]["n_shocks"]
    assert s["series"]["curve"]["n"] == 2000 and s["series"]["curve"]["grid_dim"] == "x"


def test_summary_csv_fields(report):
    df = pd.read_csv(report / "summary.csv")
    assert list(df["quantity"]) == ["rop", "n_shocks", "y", "curve"]
    for col in ("n", "mean", "std", "ci_low", "ci_high", "se", "q50", "q50_ci_low", "verdict"):
        assert col in df.columns, col
    s = json.loads((report / "summary.json").read_text())
    row = df.set_index("quantity").loc["rop"]
    assert row["mean"] == pytest.approx(s["quantities"]["rop"]["mean"])
    assert row["ci_high"] == pytest.approx(s["quantities"]["rop"]["ci_high"])


def test_qoi_selection_and_default_out_dir(known_store, tmp_path, capsys):
    import shutil

    store = tmp_path / "mine.zarr"
    shutil.copytree(known_store, store)
    assert default_out_dir(store) == tmp_path / "mine_report"
    assert main(["report", str(store), "--qoi", "n_shocks", "curve", "--no-bootstrap"]) == 0
    out = capsys.readouterr().out
    assert "n_shocks: mean known to" in out and "rop:" not in out
    s = json.loads((tmp_path / "mine_report" / "summary.json").read_text())
    assert list(s["quantities"]) == ["n_shocks"] and list(s["series"]) == ["curve"]


def test_cli_errors_missing_store_and_unknown_qoi(known_store, tmp_path, capsys):
    assert main(["report", str(tmp_path / "nope.zarr")]) == 2
    err = capsys.readouterr().err
    assert "uqdrill report: error: store not found" in err
    assert main(["report", str(known_store), "--out", str(tmp_path / "x"), "--qoi", "rpo"]) == 2
    err = capsys.readouterr().err
    assert "unknown quantity 'rpo'" in err and "rop, n_shocks, y" in err and "curve" in err
    (tmp_path / "empty").mkdir()
    assert main(["report", str(tmp_path / "empty")]) == 2
    assert "error:" in capsys.readouterr().err
    assert main(["report", str(known_store), "--out", str(tmp_path / "x"), "--threshold", "nope=1"]) == 2
    assert "nope" in capsys.readouterr().err


def test_build_report_api_returns_paths_and_summary(known_store, tmp_path):
    res = build_report(known_store, tmp_path / "r", qois=["y"], bootstrap=False)
    assert res["html"].exists() and res["summary"]["quantities"]["y"]["n"] == 2000
    assert "bootstrap_ci_low" not in res["summary"]["quantities"]["y"]


def test_report_lists_the_stopping_checks(tmp_path):
    """A store run with the runner's stopping rule: every check is listed (optional stopping)."""
    import chaospy
    from stats_helpers import RUNNER
    import stats_models

    if RUNNER is None:
        pytest.skip("needs the study runner (uqdrill.study.run)")
    Study, run = RUNNER
    study = Study(name="stop", model=stats_models.known, random={
        "a": chaospy.Gamma(4.0, scale=0.5), "u": chaospy.Uniform(0, 1), "b": chaospy.Normal(0, 0.5)},
        n_samples=100, seed=3, qois=["rop"])
    store = tmp_path / "stop.zarr"
    run(study, store=str(store), scheduler="synchronous", target_rel_error=0.03, qoi="rop", max_samples=3200)
    res = build_report(store, tmp_path / "r", bootstrap=False)
    s = res["summary"]
    assert len(s["stopping"]) >= 2 and s["stopping"][-1]["met"]
    d = s["quantities"]["rop"]
    # the report's interval is the one the stopping rule used
    last = s["stopping"][-1]
    assert last["n_ok"] == d["n"]
    assert (d["ci_high"] - d["ci_low"]) / 2 == pytest.approx(last["half_width"], rel=1e-9)
    assert d["rel_half_width"] <= 0.03 and "within the ±5 % target" in d["verdict"]
    assert "Sequential stopping checks" in res["html"].read_text()


@pytest.mark.parametrize("case", ["all_pending", "mixed"])
def test_report_survives_degenerate_quantities(tmp_path, case):
    """Nothing run yet; a constant quantity; a quantity never computed; counts with a wide range."""
    from uqdrill.store.synthetic import write_store

    n = 60
    rng = np.random.default_rng(0)
    status = np.zeros(n, np.int8) if case == "all_pending" else None
    p = write_store(tmp_path / "d.zarr", inputs={"a": rng.random(n)}, status=status,
                    qois={"const": np.ones(n), "never": np.full(n, np.nan),
                          "many": rng.poisson(500, n).astype(float)},
                    series={"s": ("time", np.linspace(0, 1, 4), rng.normal(size=(n, 4)))})
    res = build_report(p, tmp_path / "r", n_resamples=99)
    s = _strict(res["json"].read_text())
    q = s["quantities"]
    assert "not enough realisations (n = 0)" in q["never"]["verdict"]
    if case == "all_pending":
        assert s["accounting"]["n_pending"] == n and q["const"]["n"] == 0
    else:
        assert q["never"]["n_nonfinite"] == n and "no finite value" in q["never"]["verdict"]
        assert q["const"]["std"] == 0 and q["const"]["mean"] == 1
        assert q["many"]["kind"] == "count"
    html = res["html"].read_text()
    assert html.count("data:image/png;base64,") == 3 * 3 + 1
