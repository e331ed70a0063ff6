"""The output catalogue: every variable and coordinate of a drillstring simulation, declared once.

Each output is one frozen :class:`Output`: its name, stored unit (SI), ``long_name`` (the
Dataset's attribute), dims, tags and display unit. The simulation takes the names and the
attributes of its Dataset from here and only computes the values (``collect.py``); every table
of units and meanings is a view of this one tuple:

* ``QOI_UNITS`` (name -> (unit, meaning)), ``QOI_NAMES``, ``TIME_AVERAGE_QOIS`` (name -> the
  series its standard error is computed from), ``WINDOW_ERROR_QOIS``, ``EXTREME_QOIS``,
  ``EPISODE_QOIS`` (re-exported by :mod:`uqdrill.physics.simulation`);
* ``SERIES_UNITS``, ``COUNT_SERIES`` (re-exported by :mod:`uqdrill.physics.model`);
* ``SERIES_MEANING`` and ``DISPLAY`` (read by :mod:`uqdrill.units` as
  ``DRILLSTRING_SERIES_MEANING`` and the outputs' part of ``DRILLSTRING_DISPLAY``).

A new output: one entry here (with the tag ``series`` a study keeps it on the series grid) and
its value in ``collect.py`` (or ``window.py``); ``tests/dynamics/test_output_catalogue.py`` fails
until both exist. Imports nothing (a leaf: :mod:`uqdrill.units` reads it at import).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Output", "CATALOGUE", "BY_NAME", "TAGS", "tagged", "variables", "coordinates", "QOI_UNITS", "QOI_NAMES",
           "TIME_AVERAGE_QOIS", "WINDOW_ERROR_QOIS", "EXTREME_QOIS", "EPISODE_QOIS", "SERIES_UNITS", "COUNT_SERIES",
           "SERIES_MEANING", "DISPLAY"]

#: tag -> what it means for an output
TAGS = {
    "qoi": "a scalar quantity of interest over the window [transient, t_end] (a study keeps it per realisation)",
    "time_average": "a time average over the window; <name>_se and <name>_tau are computed from `averaged`",
    "window_error": "an estimator of the window's error: NaN (not an error) when the window is too short for it",
    "extreme": "an extreme over the window: the variable carries the window it was taken on (extreme_over_window)",
    "episode": "depends on the impact-episode definition: the variable carries the attribute bending_band_hz",
    "series": "a series a study keeps on its series grid (`uqdrill.physics.model.DrillstringModel`)",
    "count": "a count per output bin: summed, not sampled, onto the coarser series grid",
    "energy_column": "a column of the kernel's energy balance (`integrate.contract.ENERGY_COLUMNS`)",
    "optional": "present only when a simulation setting asks for it (keep_modal_coordinates)",
    "coordinate": "a coordinate of the Dataset, not a data variable",
}


@dataclass(frozen=True)
class Output:
    """One output of a simulation.

    unit: the stored unit, the Dataset's ``units`` attribute (None: no ``units`` attribute, for an
    index or a label); long_name: the Dataset's ``long_name`` attribute (None: none); dims: its
    dimensions (() for a quantity of interest); tags: keys of :data:`TAGS`; display: the unit an
    engineer reads it in (None: as stored); averaged: for a time average, the series its
    standard error is computed from; glossary: the report's line of meaning when it differs from
    the long name.
    """

    name: str
    unit: str | None
    long_name: str | None
    dims: tuple[str, ...] = ()
    tags: frozenset[str] = frozenset()
    display: str | None = None
    averaged: str | None = None
    glossary: str | None = None

    def __post_init__(self):
        object.__setattr__(self, "tags", frozenset(self.tags))
        unknown = sorted(self.tags - set(TAGS))
        if unknown:
            raise ValueError(f"output {self.name!r}: unknown tag(s) {unknown}; allowed: {', '.join(TAGS)}")
        if ("time_average" in self.tags) != (self.averaged is not None):
            raise ValueError(f"output {self.name!r}: a time average names the series it averages, and only it")
        if ("qoi" in self.tags) != (self.dims == ()):
            raise ValueError(f"output {self.name!r}: the quantities of interest, and only they, are scalars")

    @property
    def meaning(self) -> str:
        """One line of meaning (the report's glossary)."""
        return self.glossary or self.long_name or ""

    def attrs(self, **extra) -> dict:
        """The Dataset attributes of this output: units, long_name, then ``extra``."""
        a = {} if self.unit is None else {"units": self.unit}
        if self.long_name is not None:
            a["long_name"] = self.long_name
        return {**a, **extra}


def _q(name, unit, long_name, *tags, **kw) -> Output:
    return Output(name, unit, long_name, (), frozenset(("qoi", *tags)), **kw)


def _v(name, dims, unit, long_name, *tags, **kw) -> Output:
    return Output(name, unit, long_name, tuple(dims), frozenset(tags), **kw)


_T = ("time",)
_EXTREME = "an extreme over the window [transient, t_end]: it grows with the window by definition"
_RATIO = "(delta method; the energy stored in the window enters as an end effect)"
_QOIS = [
    _q("rop", "m/s", "rate of penetration: mean bit axial velocity over the window (a time average)", "time_average",
       display="m/h", averaged="the bit axial velocity per output interval, (u_bit(t_k+1) - u_bit(t_k)) / dt"),
    _q("n_shocks", "1", "number of impact episodes starting in the window (docs/model.md); a total: it grows in "
                        "proportion to the window, shock_rate is its rate", "episode"),
    _q("n_node_entries", "1", "number of node entries into the wall in the window (a mesh-dependent diagnostic)",
       "episode"),
    _q("mean_impact_speed", "m/s", "mean radial entry speed of the impact episodes in the window (an average over "
                                   "episodes; 0 if none)", "episode"),
    _q("max_impact_speed", "m/s", "largest radial entry speed of the impact episodes in the window (0 if none); "
                                  f"{_EXTREME}; impact_speed_p90 is its window-independent counterpart",
       "episode", "extreme"),
    _q("max_lateral_displacement", "m", "maximum radial displacement sqrt(v^2 + w^2) over nodes and window; "
                                        f"{_EXTREME} (bounded by the wall: gap plus indentation)", "extreme",
       display="mm"),
    _q("stick_slip_severity", "1", "(max - min) / mean of the bit rotation speed over the window; "
                                   f"{_EXTREME}; bit_speed_cov and stick_fraction are its window-independent "
                                   "counterparts", "extreme"),
    _q("efficiency", "1", "energy dissipated at the bit / energy injected at x = 0 over the window (a ratio of "
                          "time averages of power)", "time_average",
       averaged=f"the linearised ratio (p_bit - r (p_in - dE_mech/dt)) / mean(p_in) per output interval {_RATIO}"),
    _q("axial_efficiency", "1", "axial drilling work at the bit, integral of -F_BR u_dot_bit dt, / energy injected "
                                "at x = 0 over the window (Ritto et al. 2013's output/input power ratio; a ratio of "
                                "time averages of power; docs/model.md)", "time_average",
       averaged=f"the linearised ratio (p_axial - r (p_in - dE_mech/dt)) / mean(p_in) per output interval {_RATIO}"),
    _q("mean_weight_on_bit", "N", "mean weight on bit -F_BR over the window (a time average)", "time_average",
       display="kN", averaged="the weight on bit on the output grid"),
    _q("mean_torque_on_bit", "N m", "mean torque on bit -T_BR over the window (a time average)", "time_average",
       display="kN m", averaged="the torque on bit on the output grid"),
    _q("energy_error", "J", "largest |residual| of the energy balance over the run (a numerical-accuracy "
                            "certificate)"),
    # the window-independent counterparts of the extremes
    _q("shock_rate", "1/s", "impact episodes per second in the window: n_shocks / window duration (a time "
                            "average of the episode count per output interval)", "episode", "time_average",
       averaged="the episodes starting in each output interval / dt"),
    _q("bit_speed_cov", "1", "standard deviation (ddof 0) of the bit rotation speed over its mean over the window: "
                             "the window-independent counterpart of stick_slip_severity", "time_average",
       averaged="the linearised s / m of the bit rotation speed, -(s / m^2)(x - m) + ((x - m)^2 - s^2) / (2 s m) "
                "(delta method)"),
    _q("stick_fraction", "1", "fraction of the window the bit sticks, |bit rotation speed| < stick_speed "
                              "(simulation setting, default 1 rad/s, the velocity scale of the bit-torque "
                              "regularisation); a time average of the indicator", "time_average",
       averaged="the stick indicator |bit rotation speed| < stick_speed on the output grid"),
    _q("stored_energy_share", "1", "mechanical energy at the end of the window minus at its start, over the energy "
                                   "injected in the window: the part of the injected energy stored (> 0) or "
                                   "released (< 0) in the window, an end effect of order 1 / window in efficiency "
                                   "and axial_efficiency that their _se leave out"),
    _q("impact_speed_p90", "m/s", "90th percentile (linear interpolation) of the radial entry speeds of the impact "
                                  "episodes in the window (0 if none): the window-independent counterpart of "
                                  "max_impact_speed", "episode"),
]
#: the order in which the standard errors of the time averages are declared (that of QOI_NAMES)
_AVERAGE_ORDER = ("rop", "mean_weight_on_bit", "mean_torque_on_bit", "shock_rate", "stick_fraction",
                  "axial_efficiency", "efficiency", "bit_speed_cov")
_END_EFFECT = ("; combined in quadrature with the end effect of the stored energy, r sqrt(2) sd(E_mech) / E_in over "
               "the window")
_SE_TEXT = {  # the standard errors not computed by batch means of their averaged series
    "rop": "within-window standard error of rop: the end difference sqrt(2) sd(bit lag over the window, linear trend "
           "removed) / window (rop = V0 - lag change / window telescopes); NaN if the window holds fewer than 20 "
           "output samples (docs/time-averages.md)",
    "mean_weight_on_bit": "within-window standard error of mean_weight_on_bit: batch means (25 batches) of the weight "
                          "on bit minus its least-squares part beta v in the bit velocity, combined in quadrature "
                          "with beta rop_se (that part telescopes); NaN if the window holds fewer than 20 output "
                          "samples (docs/time-averages.md)",
}


def _errors(q: Output) -> list[Output]:
    """``<name>_se`` and ``<name>_tau`` of a time average."""
    end = _END_EFFECT if q.name in ("axial_efficiency", "efficiency") else ""
    se = _SE_TEXT.get(q.name) or (f"within-window standard error of {q.name}: batch means (25 batches of the window, "
                                  f"none shorter than 10 output samples) of {q.averaged}{end}; NaN if the window "
                                  "holds fewer than 20 output samples (docs/time-averages.md)")
    tau = f"integrated autocorrelation time of {q.averaged} over the window (Sokal's window, c = 5; docs/time-averages.md)"
    tags = ("window_error", *(("episode",) if "episode" in q.tags else ()))
    return [_q(f"{q.name}_se", q.unit, se, *tags), _q(f"{q.name}_tau", "s", tau, *tags)]


_by = {q.name: q for q in _QOIS}
_QOIS += [e for name in _AVERAGE_ORDER for e in _errors(_by[name])]
_QOIS.append(_q("mean_impact_speed_se", "m/s", "standard error of mean_impact_speed over the episodes of the window: "
                                               "sd(entry speeds, ddof 1) / sqrt(n_shocks), episodes taken as "
                                               "independent; 0 with fewer than 2 episodes", "episode"))
del _by

_LATERAL = "lateral displacement {} at x = L/2"
_VARIABLES = [
    _v("bit_displacement", _T, "m", "axial displacement of the bit u(L)", "series"),
    _v("bit_velocity", _T, "m/s", "axial velocity of the bit", "series"),
    _v("bit_rotation_speed", _T, "rad/s", "rotation speed of the bit", "series", display="rpm",
       glossary="rotation speed of the bit (stick-slip: it drops to zero and overshoots)"),
    _v("weight_on_bit", _T, "N", "weight on bit -F_BR", "series", display="kN"),
    _v("torque_on_bit", _T, "N m", "torque on bit -T_BR", "series", display="kN m"),
    _v("reaction_force", _T, "N", "axial reaction force at x = 0 (drive on string)", "series", display="kN"),
    _v("reaction_torque", _T, "N m", "reaction torque at x = 0 (drive on string)", "series", display="kN m"),
    _v("mid_v", _T, "m", _LATERAL.format("v (y)"), "series", display="mm"),
    _v("mid_w", _T, "m", _LATERAL.format("w (z)"), "series", display="mm"),
    _v("mid_v_velocity", _T, "m/s", "lateral velocity dv/dt at x = L/2", "series"),
    _v("mid_w_velocity", _T, "m/s", "lateral velocity dw/dt at x = L/2", "series"),
    _v("n_contact", _T, "1", "number of nodes in contact with the wall", "series"),
    _v("shocks", _T, "1", "impact episodes starting in [time, time + output_interval)", "series", "count", "episode",
       glossary="impact episodes starting in [time, time + output interval)"),
    _v("node_entries", _T, "1", "node entries into the wall in [time, time + output_interval) (diagnostic)", "series",
       "count", "episode", glossary="node entries into the wall in [time, time + output interval) (diagnostic)"),
    _v("bit_lag", _T, "m", "bit lag V0 t - u(L) = compression + shortening + remainder", "series"),
    _v("lag_compression", _T, "m", "axial compression of the string, -integral of N / EA dx"),
    _v("lag_shortening", _T, "m", "bending shortening, integral of (v'^2 + w'^2)/2 dx"),
    _v("lag_remainder", _T, "m", "bit lag minus compression and shortening (quadrature check)"),
    _v("shocks_per_node", ("node",), "1", "impact episodes per node (where they start) over the whole run", "episode"),
    _v("node_entries_per_node", ("node",), "1", "node entries into the wall per node over the whole run (diagnostic)",
       "episode"),
    _v("mean_axial_force", ("gauss_point",), "N", "time-mean axial force N = EA eps over the window, at the Gauss "
                                                  "points of the geometric force"),
    _v("episode_time", ("episode",), "s", "entry time of each impact episode", "episode"),
    _v("episode_x", ("episode",), "m", "position of the node that starts each episode"),
    _v("episode_node", ("episode",), "1", "node that starts each episode"),
    _v("episode_speed", ("episode",), "m/s", "radial entry speed of each episode"),
    _v("snapshot_v", ("snapshot_time", "node"), "m", "deformed shape v(x) at the snapshot times"),
    _v("snapshot_w", ("snapshot_time", "node"), "m", "deformed shape w(x) at the snapshot times"),
    _v("modal_coordinates", ("time", "mode"), "m kg^0.5", "reduced coordinates of the elastic motion", "optional"),
    _v("energy_kinetic", _T, "J", "kinetic energy of the absolute motion", "energy_column"),
    _v("energy_strain", _T, "J", "strain energy (linear and geometric)", "energy_column"),
    _v("energy_wall", _T, "J", "potential energy of the elastic wall force", "energy_column"),
    _v("energy_gravity", _T, "J", "gravity potential energy", "energy_column"),
    _v("energy_mechanical", _T, "J", "mechanical energy: kinetic + strain + wall + gravity", "energy_column"),
    _v("work_imposed", _T, "J", "cumulative work of the imposed motion (generalised reaction of the lifting)",
       "energy_column"),
    _v("work_damping", _T, "J", "cumulative work of the damping forces (<= 0)", "energy_column"),
    _v("work_wall", _T, "J", "cumulative work of the dissipative part of the wall force (<= 0)", "energy_column"),
    _v("work_friction", _T, "J", "cumulative work of the torsional wall friction (<= 0)", "energy_column"),
    _v("work_bit", _T, "J", "cumulative work of the bit force and torque (<= 0)", "energy_column"),
    _v("energy_residual", _T, "J", "energy balance residual: mechanical energy change minus all works", "energy_column",
       "series"),
    _v("energy_injected", _T, "J", "cumulative energy injected at x = 0 (reaction force and torque times imposed "
                                  "velocities)", "energy_column"),
    _v("energy_bit", _T, "J", "cumulative energy dissipated at the bit"),
]
_COORDINATES = [
    _v("time", _T, "s", None, "coordinate"),
    _v("node", ("node",), None, None, "coordinate"),
    _v("x", ("node",), "m", "position along the string", "coordinate"),
    _v("gauss_x", ("gauss_point",), "m", "position of the Gauss point", "coordinate"),
    _v("snapshot_time", ("snapshot_time",), "s", None, "coordinate"),
    _v("mode", ("mode",), None, None, "coordinate"),
    _v("mode_frequency", ("mode",), "Hz", None, "coordinate"),
    _v("mode_kind", ("mode",), None, None, "coordinate"),
]

#: every output, in the Dataset's order: the variables (series and fields, the energy balance, then
#: the quantities of interest in the order of QOI_NAMES), then the coordinates
CATALOGUE: tuple[Output, ...] = (*_VARIABLES, *_QOIS, *_COORDINATES)
BY_NAME: dict[str, Output] = {o.name: o for o in CATALOGUE}
if len(BY_NAME) != len(CATALOGUE):
    raise AssertionError("an output is declared twice in the catalogue")
del _QOIS, _VARIABLES, _COORDINATES


def tagged(tag: str) -> tuple[Output, ...]:
    """The outputs with ``tag``, in catalogue order."""
    if tag not in TAGS:
        raise ValueError(f"unknown tag {tag!r}; allowed: {', '.join(TAGS)}")
    return tuple(o for o in CATALOGUE if tag in o.tags)


def variables() -> tuple[Output, ...]:
    """The data variables (everything but the coordinates), in the Dataset's order."""
    return tuple(o for o in CATALOGUE if "coordinate" not in o.tags)


def coordinates() -> tuple[Output, ...]:
    return tagged("coordinate")


def _names(tag: str) -> tuple[str, ...]:
    return tuple(o.name for o in tagged(tag))


# ------------------------------------------------------------------ the derived views
#: quantity of interest -> (stored unit, meaning)
QOI_UNITS: dict[str, tuple[str, str]] = {o.name: (o.unit, o.long_name) for o in tagged("qoi")}
QOI_NAMES: tuple[str, ...] = tuple(QOI_UNITS)
#: the time-average quantities and the series their standard error is computed from (docs/time-averages.md)
TIME_AVERAGE_QOIS: dict[str, str] = {n: BY_NAME[n].averaged for n in _AVERAGE_ORDER}
if set(TIME_AVERAGE_QOIS) != set(_names("time_average")):
    raise AssertionError("_AVERAGE_ORDER must list every time average of the catalogue")
#: quantities that are NaN (not an error) when the window is too short for their estimator
WINDOW_ERROR_QOIS: tuple[str, ...] = _names("window_error")
#: quantities that are extremes over the window (they grow with it; docs/model.md)
EXTREME_QOIS: tuple[str, ...] = _names("extreme")
#: quantities that depend on the impact-episode definition (they carry the attribute bending_band_hz)
EPISODE_QOIS: tuple[str, ...] = tuple(o.name for o in tagged("episode") if "qoi" in o.tags)
#: the series a study keeps -> stored unit
SERIES_UNITS: dict[str, str] = {o.name: o.unit for o in tagged("series")}
#: series that are counts per output bin (summed, not sampled, onto the coarser series grid)
COUNT_SERIES: tuple[str, ...] = tuple(o.name for o in tagged("count") if "series" in o.tags)
#: the kept series -> one line of meaning (the report's glossary)
SERIES_MEANING: dict[str, str] = {o.name: o.meaning for o in tagged("series")}
#: output -> display unit (the outputs an engineer does not read as stored)
DISPLAY: dict[str, str] = {o.name: o.display for o in CATALOGUE if o.display}
