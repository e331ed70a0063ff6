"""Parameters: presets, derived properties, validation, file round trip."""

import math

import pytest

from uqdrill import Parameters
from uqdrill.params import cowper_shear_factor, parse_assignment


def test_enoc2014_preset_is_table_1_as_printed():
    p = Parameters.preset("enoc2014")
    assert p == Parameters()
    assert p.area == pytest.approx(5500e-6 * math.pi)
    assert p.inertia == pytest.approx(math.pi / 4 * (0.08**4 - 0.05**4))
    assert p.polar_inertia == pytest.approx(2 * p.inertia)
    assert p.gap == pytest.approx(0.015)
    assert p.omega == pytest.approx(50 * 2 * math.pi / 60)
    assert p.v0 == pytest.approx(5 / 3600)
    assert p.steady_weight_on_bit == pytest.approx(55.3e3, rel=2e-3)


def test_consistent_preset_derives_area_from_radii():
    p = Parameters.preset("consistent")
    assert p.area == pytest.approx(3900e-6 * math.pi)
    assert p.replace(R_int=0.03).area == pytest.approx(math.pi * (0.08**2 - 0.03**2))


def test_cowper_shear_factor_limits():
    # solid circle: 6(1+nu)/(7+6nu); thin tube: 2(1+nu)/(4+3nu)
    nu = 0.3
    assert cowper_shear_factor(0.0, 1.0, nu) == pytest.approx(6 * 1.3 / (7 + 1.8))
    assert cowper_shear_factor(0.9999, 1.0, nu) == pytest.approx(2 * 1.3 / (4 + 0.9), rel=1e-3)
    assert Parameters().shear_factor == pytest.approx(cowper_shear_factor(0.05, 0.08, 203 / 156 - 1))


def test_section_overrides_are_independent():
    p = Parameters.preset("consistent", I=1e-5, kappa=0.6)
    assert p.inertia == 1e-5 and p.shear_factor == 0.6
    assert p.polar_inertia == pytest.approx(math.pi / 2 * (0.08**4 - 0.05**4))


@pytest.mark.parametrize(
    "changes, words",
    [
        ({"mu_fz": 0.1}, ["unknown parameter name", "mu_fz", "mu_fs"]),
        ({"E": float("nan")}, ["'E'", "nan", "> 0"]),
        ({"rho": float("inf")}, ["'rho'", "> 0"]),
        ({"k_fs1": -1e10}, ["'k_fs1'", "-1e+10", "> 0"]),
        ({"L": 0.0}, ["'L'", "> 0"]),
        ({"c": -0.1}, ["'c'", ">= 0"]),
        ({"mu_fs": -0.01}, ["'mu_fs'", ">= 0"]),
        ({"R_int": 0.08}, ["'R_int'", "R_ext", "R_int < R_ext"]),
        ({"R_bh": 0.07}, ["'R_bh'", "R_bh > R_ext"]),
        ({"kappa": 1.5}, ["'kappa'", "(0, 1]"]),
        ({"gravity_direction": "x"}, ["'gravity_direction'", "'-z'"]),
        ({"G": 60e9}, ["Poisson", "nu"]),
        ({"alpha_br": "fast"}, ["'alpha_br'", "number"]),
    ],
)
def test_bad_parameter_input_names_field_and_range(changes, words):
    with pytest.raises(ValueError) as exc:
        Parameters.preset("enoc2014", **changes)
    msg = str(exc.value)
    for w in words:
        assert w in msg, msg


def test_unknown_preset_is_an_error():
    with pytest.raises(ValueError, match="unknown preset 'enoc'"):
        Parameters.preset("enoc")


@pytest.mark.parametrize("suffix", [".toml", ".json"])
@pytest.mark.parametrize("preset", ["enoc2014", "consistent"])
def test_parameter_file_round_trip(tmp_path, suffix, preset):
    p = Parameters.preset(preset, mu_fs=0.002, gravity_direction="-y", kappa=0.6)
    path = p.save(tmp_path / f"p{suffix}")
    q = Parameters.load(path)
    assert q == p and q.preset_name == preset
    assert q.area == p.area


def test_parse_assignment():
    assert parse_assignment("mu_fs=0.001") == ("mu_fs", 0.001)
    assert parse_assignment("gravity_direction=-y") == ("gravity_direction", "-y")
    with pytest.raises(ValueError, match="unknown parameter"):
        parse_assignment("muu=1")
    with pytest.raises(ValueError, match="not a number"):
        parse_assignment("mu_fs=abc")
