"""The store contract and the model adapters: one source of names, the physics behind one door."""

from __future__ import annotations

import chaospy
import pytest
import study_models as m
import zarr

from uqdrill.params import PARAMETER_UNITS, Parameters
from uqdrill.store import FORMAT_VERSION, Attr, Status, Store
from uqdrill.store.schema import META, META_VARIABLES
from uqdrill.study import Study
from uqdrill.study.adapters import ClassAdapter, DrillstringAdapter, FunctionAdapter
from uqdrill.study.sampling import generate


def test_every_numeric_parameter_has_its_units():
    assert set(PARAMETER_UNITS) == set(Parameters.numeric_field_names())


def test_status_values_and_meta_variables_are_the_documented_ones():
    assert [(s.label, int(s)) for s in Status] == [("pending", 0), ("ok", 1), ("failed", 2)]
    assert [v.name for v in META] == ["status", "error", "warning", "wall_time", "worker", "environment", "attempts", "replicate",
                                      "sample_block", "finished_at"]
    assert "realization" in META_VARIABLES


def test_the_drillstring_adapter_reads_names_and_units_from_the_model_class():
    from uqdrill.model import DrillstringModel

    s = Study(name="d", random={"mu_fs": chaospy.Uniform(1e-4, 1e-3)})
    assert isinstance(s.adapter, DrillstringAdapter)
    assert s.qoi_names() == tuple(DrillstringModel.qoi_names)
    assert s.adapter.declared_series() == tuple(DrillstringModel.series_names)
    units = s.output_units()
    assert units["mu_fs"] == PARAMETER_UNITS["mu_fs"] and units["time"] == "s"
    assert all(units[k] == v for k, v in DrillstringModel.units.items())


def test_custom_models_get_function_or_class_adapters():
    assert isinstance(Study(name="f", model=m.quadratic, random={"a": chaospy.Uniform(0, 1)}, qois=["y"]).adapter,
                      FunctionAdapter)
    assert isinstance(Study(name="c", model=m.Counting, random={"a": chaospy.Uniform(0, 1)}, qois=["y"]).adapter,
                      ClassAdapter)


def test_a_store_of_a_newer_format_is_refused_naming_both_versions(tmp_path):
    s = Study(name="t", model=m.quadratic, random={"a": chaospy.Uniform(0, 1)}, qois=["y"], n_samples=8).validate()
    path = tmp_path / "s.zarr"
    Store.create(path, s.store_layout(), generate(s, 0, 8), version="test")
    assert Store.open(path).n == 8
    zarr.open_group(path, mode="r+").attrs[Attr.FORMAT] = FORMAT_VERSION + 1
    with pytest.raises(ValueError, match=rf"store format {FORMAT_VERSION + 1}.*format {FORMAT_VERSION} and older"):
        Store.open(path)
