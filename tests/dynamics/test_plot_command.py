"""`uqdrill plot`: the bit rotation speed in rpm and the torque on bit in kN m against time, checked against
a hand conversion of the stored SI series; the energy balance's curves in distinct colours. A stored
simulation of the layout `uqdrill simulate --out` writes, made here without running the solver."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
import xarray as xr
from matplotlib.colors import to_rgb

from uqdrill import plots
from uqdrill.cli import main


def _simulation(path):
    t = np.linspace(0.0, 2.0, 401)
    rng = np.random.default_rng(0)
    x = np.linspace(0.0, 100.0, 11)
    T, X = ("time",), ("node",)
    omega = 2 * np.pi * 50 / 60  # 50 rpm, in rad/s
    speed = omega * (1 + 0.8 * np.sin(2 * np.pi * t))  # rad/s
    torque = 4.2e3 + 1.5e3 * np.cos(2 * np.pi * t)  # N m
    work = {k: np.cumsum(rng.normal(s, 1.0, t.size)) for k, s in
            (("work_imposed", 50.0), ("work_damping", -10.0), ("work_friction", -20.0), ("work_bit", -15.0),
             ("work_wall", -2.0))}
    mech = 1e4 + sum(work.values())
    ds = xr.Dataset(
        {"bit_displacement": (T, 1e-3 * t, {"units": "m"}),
         "bit_velocity": (T, np.full(t.size, 1e-3), {"units": "m/s"}),
         "bit_rotation_speed": (T, speed, {"units": "rad/s"}), "torque_on_bit": (T, torque, {"units": "N m"}),
         "shocks": (T, rng.poisson(0.2, t.size)), "shocks_per_node": (X, rng.poisson(3, x.size)),
         "mid_w": (T, 1e-3 * np.sin(t)), "mid_v": (T, 1e-3 * np.cos(t)), "mid_w_velocity": (T, np.cos(t)),
         "mid_v_velocity": (T, -np.sin(t)), "rop": ((), 1e-3, {"units": "m/s"}),
         "energy_mechanical": (T, mech), "energy_residual": (T, rng.normal(0, 0.1, t.size)),
         **{k: (T, v) for k, v in work.items()}},
        coords={"time": ("time", t, {"units": "s"}), "x": ("node", x, {"units": "m"})},
        attrs={"parameters": json.dumps({"omega": omega, "R_bh": 0.1, "R_ext": 0.08})})
    ds.to_netcdf(path)
    return ds


@pytest.fixture
def plotted(tmp_path, monkeypatch, capsys):
    ds = _simulation(tmp_path / "run.nc")
    figs = {}
    real = plots._save

    def spy(fig, path):
        figs[path.name] = fig
        fig.canvas.draw()
        out = real(fig, path)
        return out

    monkeypatch.setattr(plots, "_save", spy)
    monkeypatch.setattr(plots._plt(), "close", lambda fig=None: None)  # keep the figures for the checks
    assert main(["plot", str(tmp_path / "run.nc"), "--out", str(tmp_path / "figs")]) == 0
    printed = capsys.readouterr().out
    return ds, figs, printed, tmp_path / "figs"


def test_bit_rotation_speed_in_rpm_and_torque_on_bit_in_kn_m(plotted):
    ds, figs, printed, out = plotted
    assert "bit_rotation_torque.png" in printed and (out / "bit_rotation_torque.png").stat().st_size > 10_000
    a_speed, a_torque = figs["bit_rotation_torque.png"].axes
    assert "rpm" in a_speed.get_ylabel() and "kN m" in a_torque.get_ylabel()
    bit = [ln for ln in a_speed.lines if ln.get_label() == "bit"][0]
    np.testing.assert_allclose(bit.get_xdata(), ds.time.values)
    np.testing.assert_allclose(bit.get_ydata(), ds.bit_rotation_speed.values * 60 / (2 * np.pi), rtol=1e-9)
    np.testing.assert_allclose(a_torque.lines[0].get_ydata(), ds.torque_on_bit.values * 1e-3, rtol=1e-9)
    imposed = [ln for ln in a_speed.lines if ln.get_label().startswith("imposed")][0]
    assert imposed.get_ydata()[0] == pytest.approx(50.0) and "50 rpm" in imposed.get_label()


def test_energy_curves_have_distinct_colours_and_line_styles(plotted):
    _, figs, _, _ = plotted
    lines = figs["energy.png"].axes[0].lines
    assert len(lines) == 6
    for l1, l2 in itertools.combinations(lines, 2):
        d = np.linalg.norm(_lab(l1.get_color()) - _lab(l2.get_color()))  # CIE76 colour difference
        assert d > 20, (l1.get_label(), l2.get_label(), d)
    assert len({ln.get_linestyle() for ln in lines}) >= 4  # and not all solid


def _lab(color):
    """CIE L*a*b* (D65) of a matplotlib colour (sRGB)."""
    c = np.array(to_rgb(color))
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    xyz = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]]) @ lin
    f = xyz / np.array([0.95047, 1.0, 1.08883])
    f = np.where(f > (6 / 29) ** 3, np.cbrt(f), f / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.array([116 * f[1] - 16, 500 * (f[0] - f[1]), 200 * (f[1] - f[2])])


def test_display_units_come_from_pint_not_a_hand_factor(monkeypatch):
    """in_display_units follows uqdrill.units: a changed display unit changes the figure's numbers."""
    import uqdrill.units as U

    ds = xr.Dataset({"torque_on_bit": (("time",), np.array([1500.0]), {"units": "N m"})})
    monkeypatch.setitem(U.DRILLSTRING_DISPLAY, "torque_on_bit", "lbf ft")
    v, unit, f = plots.in_display_units(ds, "torque_on_bit")
    assert unit == "lbf ft" and v[0] == pytest.approx(1500.0 / 1.3558179483, rel=1e-6)


def test_the_paper_figures_are_in_mm_mm_per_s_and_kj(plotted):
    ds, figs, _, _ = plotted
    disp, vel = figs["fig3_bit.png"].axes
    assert "(mm)" in disp.get_ylabel() and "(mm/s)" in vel.get_ylabel()
    np.testing.assert_allclose(disp.lines[0].get_ydata(), ds.bit_displacement.values * 1e3, rtol=1e-12)
    np.testing.assert_allclose(vel.lines[0].get_ydata(), ds.bit_velocity.values * 1e3, rtol=1e-12)
    assert vel.lines[1].get_ydata()[0] == pytest.approx(1.0) and "ROP 1 mm/s" in vel.lines[1].get_label()
    mid = figs["fig5_midspan.png"].axes[0]
    np.testing.assert_allclose(mid.lines[0].get_ydata(), ds.mid_w.values * 1e3, rtol=1e-12)
    energy = figs["energy.png"].axes[0]
    assert "(kJ)" in energy.get_ylabel()
    work = [ln for ln in energy.lines if ln.get_label() == "work imposed"][0]
    np.testing.assert_allclose(work.get_ydata(), ds.work_imposed.values * 1e-3, rtol=1e-12)
