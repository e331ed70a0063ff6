"""The output catalogue (uqdrill.physics.outputs) is the one declaration of the simulation's outputs.

* a tiny simulation produces exactly the catalogue: no variable or coordinate it writes is missing
  from the catalogue, no catalogue entry is never produced, and each carries the catalogue's
  dims, units and long_name;
* every unit (stored and display) parses with pint, and each display unit converts from its
  stored unit;
* the unit and meaning tables (QOI_UNITS, SERIES_UNITS, the tag tuples, the display units and the
  glossary's meanings) are views of it;
* collect_outputs refuses an output computed but not declared, or declared but not computed.
"""

from __future__ import annotations

import numpy as np
import pytest

from uqdrill import Parameters
from uqdrill import units as U
from uqdrill.physics import collect, model, outputs, simulation
from uqdrill.physics.integrate.contract import ENERGY_COLUMNS
from uqdrill.physics.simulation import SimulationSettings, simulate


@pytest.fixture(scope="module")
def ds():
    return simulate(Parameters.preset("enoc2014"), t_end=1.0, n_elements=12, transient=0.4,
                    keep_modal_coordinates=True, progress=False)


def test_a_simulation_produces_exactly_the_catalogue(ds):
    declared_vars = {o.name for o in outputs.variables()}
    declared_coords = {o.name for o in outputs.coordinates()}
    produced_vars, produced_coords = set(ds.data_vars), set(ds.coords)
    assert not produced_vars - declared_vars, f"produced but not in the catalogue: {sorted(produced_vars - declared_vars)}"
    assert not declared_vars - produced_vars, f"in the catalogue but never produced: {sorted(declared_vars - produced_vars)}"
    assert produced_coords == declared_coords
    for o in outputs.CATALOGUE:
        v = ds[o.name]
        assert v.dims == o.dims, o.name
        assert v.attrs.get("units") == o.unit and v.attrs.get("long_name") == o.long_name, o.name
        assert ("bending_band_hz" in v.attrs) == ("episode" in o.tags), o.name
        assert ("extreme_over_window" in v.attrs) == ("extreme" in o.tags), o.name
    assert list(ds.data_vars)[-len(outputs.QOI_NAMES):] == list(outputs.QOI_NAMES)


def test_the_optional_outputs_only_when_asked():
    out = simulation.run_simulation(Parameters.preset("enoc2014"), t_end=0.2, n_elements=12, progress=False)
    optional = {o.name for o in outputs.tagged("optional")}
    assert optional and not optional & set(out.variables)
    assert set(out.variables) == {o.name for o in outputs.variables()} - optional


def test_every_unit_parses_with_pint_and_each_display_unit_converts_from_its_stored_unit():
    ureg = U.registry()
    for o in outputs.CATALOGUE:
        if o.unit is not None:
            ureg.Quantity(1.0, o.unit)  # raises on an unknown unit
        if o.display is not None:
            ureg.Quantity(1.0, o.display)
            assert U.conversion_factor(o.unit, o.display) > 0, o.name
    for name, shown in U.DRILLSTRING_DISPLAY.items():
        ureg.Quantity(1.0, shown)


def test_the_tables_are_views_of_the_catalogue():
    by = outputs.BY_NAME
    assert simulation.QOI_UNITS == {n: (by[n].unit, by[n].long_name) for n in outputs.QOI_NAMES}
    assert simulation.QOI_NAMES == tuple(o.name for o in outputs.CATALOGUE if "qoi" in o.tags)
    assert set(simulation.TIME_AVERAGE_QOIS) == {o.name for o in outputs.tagged("time_average")}
    assert all(f"{q}_se" in by and f"{q}_tau" in by for q in simulation.TIME_AVERAGE_QOIS)
    assert set(simulation.WINDOW_ERROR_QOIS) == {n for n in outputs.QOI_NAMES if n.endswith(("_se", "_tau"))} - {
        "mean_impact_speed_se"}
    assert set(simulation.EXTREME_QOIS) == {"max_impact_speed", "max_lateral_displacement", "stick_slip_severity"}
    assert set(simulation._EPISODE_QOIS) == set(outputs.EPISODE_QOIS)
    assert model.SERIES_UNITS == {o.name: o.unit for o in outputs.tagged("series")}
    assert model.DrillstringModel.series_names == tuple(model.SERIES_UNITS)
    assert set(model.COUNT_SERIES) == {"shocks", "node_entries"}
    assert set(U.DRILLSTRING_SERIES_MEANING) == set(model.SERIES_UNITS)
    assert U.DRILLSTRING_SERIES_MEANING["bit_velocity"] == by["bit_velocity"].long_name
    assert {k: U.DRILLSTRING_DISPLAY[k] for k in outputs.DISPLAY} == outputs.DISPLAY
    assert tuple(o.name for o in outputs.tagged("energy_column")) == ENERGY_COLUMNS
    for o in outputs.CATALOGUE:
        assert o.tags <= set(outputs.TAGS), o.name


def test_an_output_is_declared_with_known_tags_and_a_scalar_is_a_quantity():
    with pytest.raises(ValueError, match="unknown tag"):
        outputs.Output("x", "m", "x", ("time",), frozenset({"no_such_tag"}))
    with pytest.raises(ValueError, match="scalars"):
        outputs.Output("x", "m", "x", (), frozenset())
    with pytest.raises(ValueError, match="time average"):
        outputs.Output("x", "m", "x", (), frozenset({"qoi", "time_average"}))


def test_collect_refuses_an_output_not_in_the_catalogue_and_one_never_computed():
    s = SimulationSettings(t_end=1.0, n_elements=12)
    t = np.linspace(0.0, 1.0, 11)
    values = {o.name: np.zeros(11) for o in outputs.variables() if "qoi" not in o.tags}
    qoi = {n: 0.0 for n in outputs.QOI_NAMES}
    assert set(collect._variables(values, qoi, s, t, 0)) == {o.name for o in outputs.variables()}
    with pytest.raises(AssertionError, match="not in the output catalogue"):
        collect._variables({**values, "undeclared_series": np.zeros(11)}, qoi, s, t, 0)
    del values["bit_velocity"]
    with pytest.raises(AssertionError, match="'bit_velocity' of the output catalogue is not computed"):
        collect._variables(values, qoi, s, t, 0)
