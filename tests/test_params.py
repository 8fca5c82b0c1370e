"""Parameter set: nominal values, ranges, and every validation error path."""
import math

import pytest

from model.params import NOMINAL, RANGES, UNITS, EHAParams, field_names


def test_nominal_values_match_table_1():
    p = NOMINAL
    assert (p.V_d, p.tau_m, p.K_m, p.A_a, p.alpha) == (8e-6, 3.0, 5.8, 3167e-6, 0.75)
    assert (p.C, p.m_rod, p.m_L, p.f, p.k) == (3.46e-12, 10.0, 300.0, 900.0, 130e3)
    assert (p.K_a, p.K_b, p.p_c, p.g, p.u_max) == (4.65e-10, 4.65e-10, 5.5e5, 9.81, 10.0)
    assert p.K_i == 0.0 and p.makeup == "charge" and p.x_p0 == 0.0
    assert p.M == 310.0 and p.A_b == pytest.approx(0.75 * 3167e-6, rel=1e-15)


def test_ranges_contain_nominal_and_every_field_has_a_unit():
    for name, (lo, hi) in RANGES.items():
        assert lo <= getattr(NOMINAL, name) <= hi, name
    assert RANGES["K_i"] == (0.0, 2.4e-11)
    assert set(field_names()) == set(UNITS)


@pytest.mark.parametrize(
    "name, value, message",
    [
        ("m_rod", 0.0, "m_rod must be > 0"),
        ("m_rod", -1.0, "m_rod must be > 0"),
        ("C", 0.0, "C must be > 0"),
        ("V_d", -8e-6, "V_d must be > 0"),
        ("tau_m", 0.0, "tau_m must be > 0"),
        ("K_m", 0.0, "K_m must be > 0"),
        ("A_a", 0.0, "A_a must be > 0"),
        ("u_max", 0.0, "u_max must be > 0"),
        ("g", 0.0, "g must be > 0"),
        ("alpha", 0.0, "alpha must be in (0, 1]"),
        ("alpha", 1.5, "alpha must be in (0, 1]"),
        ("m_L", -1.0, "m_L must be >= 0"),
        ("f", -1.0, "f must be >= 0"),
        ("k", -1.0, "k must be >= 0"),
        ("K_a", -1e-10, "K_a must be >= 0"),
        ("K_b", -1e-10, "K_b must be >= 0"),
        ("K_i", -1e-12, "K_i must be >= 0"),
        ("p_c", -1.0, "p_c must be >= 0"),
        ("p_hys", -1.0, "p_hys must be >= 0"),
        ("C", math.nan, "C must be finite"),
        ("k", math.inf, "k must be finite"),
        ("x_p0", -math.inf, "x_p0 must be finite"),
        ("m_L", "300", "m_L must be a number"),
        ("f", True, "f must be a number"),
        ("makeup", "leaky", "makeup must be one of"),
    ],
)
def test_invalid_parameter_names_parameter_and_value(name, value, message):
    with pytest.raises(ValueError) as err:
        EHAParams(**{name: value})
    text = str(err.value)
    assert message in text and "\n" not in text
    assert repr(value) in text or name == "makeup" and "'leaky'" in text


def test_replace_validates_and_rejects_unknown_names():
    assert NOMINAL.replace(m_L=0.0).M == 10.0
    with pytest.raises(ValueError, match="m_L must be >= 0"):
        NOMINAL.replace(m_L=-5.0)
    with pytest.raises(ValueError, match="unknown EHA parameter 'mass'"):
        NOMINAL.replace(mass=3.0)
