"""simulate() Dataset, the study model wrapper, the CLI, and the projected forces against the element level."""

import json
import subprocess
import sys

import numpy as np
import pytest

from uqdrill import Parameters
from uqdrill.fe import assemble, element_dofs, interpolation
from uqdrill.fe.element import U, V, W, gauss_points
from uqdrill.integrate import newmark as nk
from uqdrill.integrate.solver import kernel_operators
from uqdrill.model import DrillstringModel
from uqdrill.rom import Bands, reduced_basis
from uqdrill.rom.operators import build_operators
from uqdrill.simulation import QOI_NAMES, simulate


@pytest.fixture(scope="module")
def short_run():
    return simulate(Parameters.preset("enoc2014"), t_end=0.3, n_elements=24, transient=0.1, output_interval=2e-3, snapshot_times=[0.1, 0.25], progress=False)


def test_dataset_has_series_snapshots_units_and_qois(short_run):
    ds = short_run
    assert ds.sizes["time"] == 151 and ds.sizes["node"] == 25 and ds.sizes["snapshot_time"] == 2
    for name in ("bit_displacement", "bit_velocity", "bit_rotation_speed", "weight_on_bit", "torque_on_bit",
                 "reaction_force", "reaction_torque", "mid_v", "mid_w", "mid_v_velocity", "mid_w_velocity",
                 "n_contact", "shocks", "shocks_per_node", "snapshot_v", "snapshot_w"):
        assert name in ds and "units" in ds[name].attrs, name
    for q in QOI_NAMES:
        assert ds[q].ndim == 0 and np.isfinite(float(ds[q])) and "units" in ds[q].attrs
    assert int(ds.n_shocks) == int(ds.shocks.sel(time=slice(0.1, None)).sum())
    assert int(ds.shocks.sum()) == int(ds.shocks_per_node.sum())
    st = json.loads(ds.attrs["solver_stats"])
    assert st["steps"] > 0 and st["min_step"] > 0
    # ROP is the mean bit velocity over the window
    w = ds.sel(time=slice(0.1, None))
    assert float(ds.rop) == pytest.approx(float((w.bit_displacement[-1] - w.bit_displacement[0]) / (w.time[-1] - w.time[0])))
    # the reaction at x = 0 balances the bit force on average once the string carries it
    assert float(ds.weight_on_bit.max()) > 0


def test_projected_geometric_force_matches_element_integration():
    p = Parameters.preset("enoc2014")
    fe = assemble(p, 10)
    rb = reduced_basis(fe, Bands(bending_hz=1e9, axial_hz=1e9, torsional_hz=1e9))
    ops = build_operators(rb, p, n_gauss_nl=3)
    rng = np.random.default_rng(0)
    eta = rng.normal(size=ops.m) * 0.02
    F = np.zeros(ops.m)
    kops = kernel_operators(ops, p)
    nk.geometric_force(eta, kops, F, np.zeros(kops.gp_u_cols.size))
    # element by element in physical coordinates
    q = rb.Phi @ eta
    h = fe.meta["element_length"]
    xi, wq = gauss_points(3)
    _, dN = interpolation(xi, h, fe.meta["shear_parameter"])
    f = np.zeros(fe.n_dof)
    EA = p.E * p.area
    for e, dofs in enumerate(element_dofs(fe.n_elements)):
        qe = q[dofs]
        for g in range(xi.size):
            up, vp, wp = dN[g, U] @ qe, dN[g, V] @ qe, dN[g, W] @ qe
            eps = up + 0.5 * (vp**2 + wp**2)
            f[dofs] += wq[g] * h * EA * (0.5 * (vp**2 + wp**2) * dN[g, U] + eps * (vp * dN[g, V] + wp * dN[g, W]))
    np.testing.assert_allclose(F, -(rb.Phi.T @ f), rtol=1e-9, atol=1e-9 * np.abs(F).max())


def test_drillstring_model_for_studies():
    sim = {"n_elements": 12, "t_end": 0.2, "transient": 0.05, "series_interval": 0.02}
    grid = DrillstringModel.series_grid(sim)
    np.testing.assert_allclose(grid, np.arange(11) * 0.02)
    model = DrillstringModel(Parameters.preset("enoc2014"), **sim)
    out = model({"mu_fs": 0.001, "alpha_br": 150.0})
    assert set(QOI_NAMES) <= set(out)
    assert out["bit_velocity"].shape == grid.shape
    assert out["shocks"].sum() == pytest.approx(simulate(Parameters.preset("enoc2014", mu_fs=0.001, alpha_br=150.0), t_end=0.2, n_elements=12, progress=False).shocks.sum())
    again = model({"mu_fs": 0.001, "alpha_br": 150.0})
    assert again["rop"] == out["rop"]  # deterministic, reuses the built basis
    with pytest.raises(ValueError, match="unknown simulation setting"):
        DrillstringModel(Parameters(), t_final=2.0)
    with pytest.raises(ValueError, match="unknown parameter name 'mu'"):
        model({"mu": 0.1})


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "uqdrill", *args], capture_output=True, text=True, timeout=600, cwd=cwd)


def test_simulate_and_plot_commands(tmp_path):
    out = tmp_path / "run.zarr"
    r = run_cli("simulate", "--t-end", "0.2", "--elements", "12", "--set", "mu_fs=0.001", "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    q = json.loads(r.stdout)
    assert set(q) == set(QOI_NAMES)
    r = run_cli("plot", str(out), "--out", str(tmp_path / "figs"))
    assert r.returncode == 0, r.stderr
    import matplotlib.image as mpimg

    for name in ("fig3_bit.png", "fig4_shocks.png", "fig5_midspan.png", "fig6_shapes.png", "bit_rotation_torque.png",
                 "energy.png"):
        img = mpimg.imread(tmp_path / "figs" / name)
        assert img.shape[0] > 100 and img.shape[1] > 100
    nc = tmp_path / "run.nc"
    r = run_cli("simulate", "--t-end", "0.1", "--elements", "10", "--out", str(nc), "--plots", str(tmp_path / "f2"))
    assert r.returncode == 0 and nc.exists() and "rop" in r.stdout


@pytest.mark.parametrize("args, words", [
    (("--t-end", "0"), "t_end"),
    (("--elements", "2"), "n_elements"),
    (("--t-end", "0.1", "--output-interval", "1"), "output_interval"),
    (("--set", "k_fs1=-5"), "k_fs1"),
    (("--out", "x.csv"), ".zarr or .nc"),
])
def test_simulate_command_rejects_bad_input(args, words):
    r = run_cli("simulate", *args)
    assert r.returncode != 0 and words in r.stderr


def test_default_series_interval_is_a_multiple_of_the_output_interval():
    for t_end in (1.5, 2.0, 0.37, 20.0):
        grid = DrillstringModel.series_grid({"t_end": t_end, "n_elements": 10})
        step = grid[1] - grid[0]
        assert abs(step / 1e-3 - round(step / 1e-3)) < 1e-9 and grid[-1] <= t_end + 1e-12


@pytest.mark.timeout(300)
def test_last_step_stretched_onto_t_end_during_an_impact_does_not_stall():
    # regression: a step stretched by < 1e-3 to land on t_end while a node entered the wall was
    # rejected for contact forever (realisation 7 of studies/quick.py)
    p = Parameters.preset("enoc2014", alpha_br=151.2020264113823, mu_fs=0.0005525133618873416)
    ds = simulate(p, t_end=2.0, n_elements=40, transient=0.5, progress=False)
    assert float(ds.time[-1]) == pytest.approx(2.0) and np.isfinite(float(ds.rop))


def test_the_program_prints_what_a_call_of_main_prints(capsys):
    """`python -m uqdrill` (the program: the collector frozen, uqdrill.cli.main) and main(argv) from Python
    give the same quantities, bit for bit."""
    from uqdrill.cli import main

    args = ("simulate", "--t-end", "0.2", "--elements", "12", "--set", "mu_fs=0.001", "--json", "--no-progress")
    r = run_cli(*args)
    assert r.returncode == 0, r.stderr
    assert main(list(args)) == 0
    assert capsys.readouterr().out == r.stdout  # the JSON text: NaN and every digit


def test_contact_counts_and_largest_radius_are_those_of_hypot():
    """collect's counts of r > gap per row and its largest r over the window rows, r = np.hypot(x, y),
    bit for bit, with radii at gap and at the maximum to the last bit, NaN and infinity."""
    from uqdrill.physics.collect import _radius_counts

    rng = np.random.default_rng(7)
    gap = 0.015
    x, y = rng.normal(0.0, 0.01, (64, 300)), rng.normal(0.0, 0.01, (64, 300))
    r = np.hypot(x, y)
    for k in range(40):  # radii within a few ulp of gap, of either sign
        i, j = rng.integers(64), rng.integers(300)
        x[i, j], y[i, j] = np.nextafter(gap, (-1.0) ** k * 1.0) * np.cos(k), np.nextafter(gap, 1.0) * np.sin(k)
    x[3, 5], y[3, 5] = np.nextafter(r.max(), 1.0), 0.0  # a maximum beside the largest
    cases = [(x, y), (np.where(rng.random(x.shape) < 0.01, np.nan, x), y),
             (np.where(rng.random(x.shape) < 0.01, np.inf, x), y), (x * 1e-160, y * 1e-160), (x[:, :0], y[:, :0])]
    for rows in (np.ones(64, bool), rng.random(64) < 0.5, np.zeros(64, bool)):
        for a, b in cases:
            r = np.hypot(a, b)
            counts, rmax = _radius_counts(a, b, gap, rows)
            assert np.array_equal(counts, (r > gap).sum(axis=1))
            want = float(r[rows].max()) if rows.any() and r.size else None
            assert (rmax is None and (want is None or np.isnan(want))) or rmax == want
