"""Figures of one simulation, after ENOC 2014 figures 3-6."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def open_run(path: str | Path) -> xr.Dataset:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"simulation result {str(path)!r} does not exist")
    try:
        if path.suffix == ".nc":
            return xr.open_dataset(path)
        return xr.open_zarr(path, consolidated=False)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"cannot read {str(path)!r} as a simulation (.zarr or .nc): {type(exc).__name__}: {exc}") from None


#: the energy balance's curves: distinct colours of the qualitative tab10 palette, distinct line styles
ENERGY_CURVES = (("mechanical energy change", "tab:blue", "-"), ("work_imposed", "tab:orange", "--"),
                 ("work_damping", "tab:green", "-."), ("work_friction", "tab:red", ":"),
                 ("work_bit", "tab:purple", (0, (5, 1, 1, 1, 1, 1))), ("work_wall", "black", (0, (1, 2))))


def in_display_units(ds: xr.Dataset, name: str) -> tuple[np.ndarray, str, float]:
    """A stored (SI) series in the drillstring's display unit (pint, :func:`uqdrill.units.display_unit`):
    (values, unit, factor)."""
    from uqdrill.units import display_unit, pretty_unit

    unit, factor = display_unit(name, str(ds[name].attrs.get("units", "")), drillstring=True)
    return np.asarray(ds[name].values, dtype=float) * factor, pretty_unit(unit), factor


def in_unit(ds: xr.Dataset, name: str, unit: str, default: str = "m") -> np.ndarray:
    """The stored series ``name`` in ``unit`` (pint, from the series' ``units`` attribute; ``default``
    where it has none)."""
    from uqdrill.units import conversion_factor

    return np.asarray(ds[name].values, dtype=float) * conversion_factor(str(ds[name].attrs.get("units") or default),
                                                                          unit)


def plot_run(ds: xr.Dataset, out: str | Path) -> list[Path]:
    """Write fig3_bit.png, fig4_shocks.png, fig5_midspan.png, fig6_shapes.png (after the paper's
    figures 3-6), bit_rotation_torque.png (bit rotation speed in rpm and torque on bit in kN m, the
    stick-slip signals) and energy.png (the energy balance) into `out`. Units are converted by pint."""
    from uqdrill.units import conversion_factor

    plt = _plt()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t = ds.time.values
    files = []

    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    ax[0].plot(t, in_unit(ds, "bit_displacement", "mm"), lw=0.8)
    ax[0].set(xlabel="time (s)", ylabel="displacement (mm)", title="drill-bit displacement in x")
    ax[1].plot(t, in_unit(ds, "bit_velocity", "mm/s", "m/s"), lw=0.6)
    rop = float(in_unit(ds, "rop", "mm/s", "m/s"))
    ax[1].axhline(rop, color="k", ls="--", lw=0.8, label=f"ROP {rop:.3g} mm/s")
    ax[1].set(xlabel="time (s)", ylabel="velocity (mm/s)", title="drill-bit velocity in x")
    ax[1].legend(loc="upper right", fontsize=8)
    files.append(_save(fig, out / "fig3_bit.png"))

    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    dt_bin = max(float(t[-1]) / 100.0, float(t[1] - t[0]))
    edges = np.arange(0.0, float(t[-1]) + dt_bin, dt_bin)
    counts, _ = np.histogram(t, bins=edges, weights=ds.shocks.values)
    ax[0].bar(edges[:-1], counts, width=dt_bin, align="edge")
    ax[0].set(xlabel="time (s)", ylabel=f"impact episodes per {dt_bin:.3g} s", title="shock evolution")
    x = ds.x.values
    n_bins = min(100, x.size - 1)
    pos_edges = np.linspace(float(x[0]), float(x[-1]), n_bins + 1)
    counts_x, _ = np.histogram(x, bins=pos_edges, weights=ds.shocks_per_node.values)
    ax[1].bar(pos_edges[:-1], counts_x, width=float(pos_edges[1] - pos_edges[0]), align="edge")
    ax[1].set(xlabel="position (m)", ylabel=f"impact episodes per {pos_edges[1] - pos_edges[0]:.3g} m",
              title="shock distribution")
    files.append(_save(fig, out / "fig4_shocks.png"))

    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    ax[0].plot(t, in_unit(ds, "mid_w", "mm"), lw=0.6, label="w (z)")
    ax[0].plot(t, in_unit(ds, "mid_v", "mm"), lw=0.6, alpha=0.7, label="v (y)")
    ax[0].set(xlabel="time (s)", ylabel="deflection (mm)", title="beam deflection at x = L/2")
    ax[0].legend(fontsize=8)
    ax[1].plot(t, ds.mid_w_velocity.values, lw=0.6, label="dw/dt")
    ax[1].plot(t, ds.mid_v_velocity.values, lw=0.6, alpha=0.7, label="dv/dt")
    ax[1].set(xlabel="time (s)", ylabel="velocity (m/s)", title="beam velocity at x = L/2")
    ax[1].legend(fontsize=8)
    files.append(_save(fig, out / "fig5_midspan.png"))

    ns = ds.sizes.get("snapshot_time", 0)
    if ns:
        cols = min(ns, 2)
        rows = int(np.ceil(ns / cols))
        fig, axes = plt.subplots(rows, cols, figsize=(11, 3.2 * rows), squeeze=False)
        snap_w, snap_v = in_unit(ds, "snapshot_w", "mm"), in_unit(ds, "snapshot_v", "mm")
        gap = None
        try:
            import json

            p = json.loads(ds.attrs["parameters"])
            gap = p["R_bh"] - p["R_ext"]
        except Exception:
            pass
        for k in range(rows * cols):
            a = axes.flat[k]
            if k >= ns:
                a.axis("off")
                continue
            a.plot(ds.x.values, snap_w[k], lw=1.0, label="w (z)")
            a.plot(ds.x.values, snap_v[k], lw=0.8, alpha=0.7, label="v (y)")
            if gap:
                for s in (-1, 1):
                    a.axhline(s * gap * conversion_factor("m", "mm"), color="k", lw=0.8)
            a.set(xlabel="position (m)", ylabel="deflection (mm)", title=f"time = {float(ds.snapshot_time[k]):.3f} s")
            a.legend(fontsize=7, loc="upper left")
        files.append(_save(fig, out / "fig6_shapes.png"))
    if "bit_rotation_speed" in ds and "torque_on_bit" in ds:
        files.append(_save(_stick_slip_figure(plt, ds), out / "bit_rotation_torque.png"))
    if "energy_residual" in ds:
        fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
        e0 = float(ds.energy_mechanical[0])
        for name, color, ls in ENERGY_CURVES:
            y = ds.energy_mechanical.values - e0 if name == ENERGY_CURVES[0][0] else ds[name].values
            ax[0].plot(t, y * conversion_factor("J", "kJ"), lw=1.0, color=color, ls=ls, label=name.replace("_", " "))
        ax[0].set(xlabel="time (s)", ylabel="energy (kJ)", title="energy balance")
        ax[0].legend(fontsize=7)
        ax[1].plot(t, ds.energy_residual.values, lw=0.8)
        ax[1].set(xlabel="time (s)", ylabel="residual (J)",
                  title=f"residual: energy change - works (max {float(np.abs(ds.energy_residual).max()):.3g} J)")
        files.append(_save(fig, out / "energy.png"))
    return files


def _stick_slip_figure(plt, ds: xr.Dataset):
    """Bit rotation speed (rpm) with the imposed speed, and torque on bit (kN m), against time."""
    t = ds.time.values
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    speed, su, sf = in_display_units(ds, "bit_rotation_speed")
    ax[0].plot(t, speed, lw=0.7, color="tab:blue", label="bit")
    try:
        import json

        omega = float(json.loads(ds.attrs["parameters"])["omega"])  # stored in rad/s, as the series
        ax[0].axhline(omega * sf, color="k", ls="--", lw=0.8, label=f"imposed {omega * sf:.3g} {su}")
    except (KeyError, TypeError, ValueError):
        pass
    ax[0].set(xlabel="time (s)", ylabel=f"rotation speed ({su})", title="bit rotation speed")
    ax[0].legend(loc="upper right", fontsize=8)
    torque, tu, _ = in_display_units(ds, "torque_on_bit")
    ax[1].plot(t, torque, lw=0.7, color="tab:orange")
    ax[1].set(xlabel="time (s)", ylabel=f"torque ({tu})", title="torque on bit")
    return fig


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path
