import math

import pytest

from porosurrogate.params import BearingGeometry, Material, ParameterError, parse_overrides, preset


def test_cartilage_preset_derived_values():
    m = preset("cartilage")
    assert m.shear_modulus == 0.3e6 and m.bulk_modulus == 0.2e6
    assert m.aggregate_modulus == pytest.approx(0.56e6)
    # S = eps0 chi + (1 - alpha)(alpha - eps0)/K
    assert m.storage == pytest.approx(0.8 * 0.1e-9 + 0.1 * 0.1 / 0.2e6)
    # DESIGN.md: 57.0 + 2.0 = 59.0 kPa at 10 % compression
    assert m.uniaxial_stress(0.9) == pytest.approx(59.0e3, rel=2e-3)


@pytest.mark.parametrize("field,value,fragment", [
    ("kappa", 0.0, "kappa = 0"),
    ("kappa", -1e-15, "allowed (0, inf)"),
    ("shear_modulus", float("nan"), "not a finite number"),
    ("alpha", 1.5, "allowed (0, 1]"),
    ("alpha", 0.0, "alpha = 0"),
    ("bulk_modulus", -3.0, "bulk_modulus"),
])
def test_bad_material_values_raise_one_line(field, value, fragment):
    with pytest.raises(ParameterError) as err:
        preset("bearing", **{field: value})
    msg = str(err.value)
    assert fragment in msg and "\n" not in msg


def test_unknown_preset_and_override():
    with pytest.raises(ParameterError, match="unknown preset"):
        preset("steel")
    with pytest.raises(ParameterError, match="unknown parameter 'youngs'"):
        preset("cartilage", youngs=1.0)


def test_overrides_and_geometry_validation():
    assert parse_overrides(["kappa=1e-14", "alpha = 0.8"]) == {"kappa": 1e-14, "alpha": 0.8}
    with pytest.raises(ParameterError, match="NAME=VALUE"):
        parse_overrides(["kappa"])
    with pytest.raises(ParameterError, match="width"):
        BearingGeometry(width=50e-3)
    with pytest.raises(ParameterError, match="speed"):
        BearingGeometry(speed=0.0)
    assert math.isclose(BearingGeometry().thickness, 2e-3)


def test_negative_storage_is_rejected():
    m = Material(shear_modulus=1.0, bulk_modulus=1.0, alpha=0.5, chi=0.0, porosity=0.9, viscosity=1.0, kappa=1.0)
    with pytest.raises(ParameterError, match="storage"):
        _ = m.storage
