"""Uncertainty sets of Table 1 and the vectorized P1-P4 (controllers.uncertainty)."""
import numpy as np
import pytest

from controllers import batchlti as bl
from controllers import uncertainty as u
from model.params import NOMINAL, RANGES


def test_grid_sizes_match_model_md():
    # 7 common parameters, + K_a (III) / K_b (IV): 2*3^7 + 2*3^8 per leakage level
    assert len(u.design_set("N")) == 2 * 3**7 + 2 * 3**8 == 17496
    assert len(u.design_set("FTC")) == 5 * 17496 == 87480
    assert len(u.vertices()) == 2 * 2**7 + 2 * 2**8


def test_grid_spans_table1_ranges():
    s = u.design_set("FTC")
    for name in u.COMMON + ("K_i",):
        assert s.values[name].min() == RANGES[name][0]
        assert s.values[name].max() == RANGES[name][1]
    for q, name in ((3, "K_a"), (4, "K_b")):
        v = s.values[name][s.quadrant == q]
        assert set(np.round(v / 1e-10, 6)) == {2.08, 3.365, 4.65}


def test_random_is_seeded_and_in_range():
    a, b = u.random(500, seed=7), u.random(500, seed=7)
    for name in u.VARYING:
        np.testing.assert_array_equal(a.values[name], b.values[name])
        lo, hi = RANGES[name]
        assert lo <= a.values[name].min() and a.values[name].max() <= hi
    assert set(a.quadrant) == {1, 2, 3, 4}
    assert not np.array_equal(u.random(500, seed=8).values["C"], a.values["C"])
    assert np.all(u.random(50, seed=1, leak=False).values["K_i"] == 0.0)


def test_p1_low_frequency_velocity_gain():
    # K_i = 0: x'/omega at DC is (1+a^2) A V_d / (k C + (1+a^2) A^2)
    p = NOMINAL
    P = u.nominal(1).freqresp([1e-4])[0, 0]
    a2 = 1 + p.alpha**2
    expect = p.K_m * a2 * p.A_a * p.V_d / (p.k * p.C + a2 * p.A_a**2)
    assert abs(P * 1e-4j / expect - 1) < 1e-4  # motor and mechanical poles: O(w)


def test_leak_removes_integrator_only_with_spring():
    w = np.array([1e-5, 1e-4])
    for k in (0.0, 130e3):
        base = NOMINAL.replace(K_i=2.4e-11, k=k)
        for q in (1, 2, 3, 4):
            P = u.from_params(base, q).freqresp(w)[0]
            ratio = abs(P[0] / P[1])  # 10 for an integrator, 1 for type 0
            assert ratio == pytest.approx(10.0 if k == 0 else 1.0, rel=2e-3)


def test_vectorized_matches_linear_module():
    linear = pytest.importorskip("model.linear")
    s = u.random(40, seed=3)
    w = np.logspace(-1, 3, 50)
    P = s.freqresp(w)
    for i in range(len(s)):
        p, q = s.member(i)
        sys_ = getattr(linear, f"P{q}")(p)
        np.testing.assert_allclose(sys_(1j * w), P[i], rtol=1e-9)


def test_batch_roots_and_zoh_against_python_control():
    control = pytest.importorskip("control")
    s = u.random(20, seed=5)
    num, den = s.coefficients()
    r = bl.roots_rows(den)
    Ts = 0.005
    lam, beta, res = bl.zoh_modal(num, den, Ts)
    z = np.exp(1j * np.array([0.5, 10.0, 85.0, 400.0]) * Ts)
    Pd = bl.modal_freqresp(lam, beta, res, z)
    for i in range(len(s)):
        n_i, d_i = np.trim_zeros(num[i], "f"), np.trim_zeros(den[i], "f")
        np.testing.assert_allclose(np.sort_complex(r[i][~np.isnan(r[i])]),
                                   np.sort_complex(np.roots(d_i)), rtol=1e-8)
        sysd = control.c2d(control.tf(n_i, d_i), Ts, "zoh")
        np.testing.assert_allclose(Pd[i], sysd(z), rtol=1e-6)


def test_step_rows_against_python_control():
    control = pytest.importorskip("control")
    H = control.tf([2.0, 5.0], [1.0, 3.0, 900.0]) * control.tf([1.0], [2.0, 1.0])
    t = np.arange(0.0, 8.0, 0.01)
    y = bl.step_rows(np.array([H.num[0][0]]), np.array([H.den[0][0]]), t)[0]
    _, y_ref = control.step_response(H, t)
    np.testing.assert_allclose(y, y_ref, atol=1e-9)


def test_bad_quadrant_is_one_line_error():
    s = u.nominal()
    with pytest.raises(ValueError, match="quadrant must be 1-4"):
        u.PlantSet(dict(s.values), [5])
