"""Templates, QFT bounds (controllers.templates, controllers.bounds) and the automatic
loop shaping (controllers.loopshape)."""
import numpy as np
import pytest

from controllers import bounds as bd
from controllers import designs as d
from controllers import templates as tp
from controllers import uncertainty as u


@pytest.fixture(scope="module")
def leaky():
    w = np.array([0.1, 1.0, 2.0, 10.0])
    return tp.compute(u.design_set("FTC"), w), tp.compute(u.nominal(), w)


def test_template_phase_continuous_and_exact(leaky):
    tmpl, _ = leaky
    s = u.design_set("FTC")
    P = s.freqresp(tmpl.w)
    np.testing.assert_allclose(10 ** (tmpl.mag / 20), np.abs(P), rtol=1e-12)
    np.testing.assert_allclose(np.exp(1j * np.radians(tmpl.phase)), P / np.abs(P), atol=1e-9)
    # leakage widens the low-frequency template by up to 90 deg of phase (article 3.1)
    span = np.ptp(tmpl.phase[:, 0])
    assert 70.0 < span <= 90.0
    n0 = tp.compute(u.design_set("N"), tmpl.w)
    assert np.ptp(n0.phase[:, 0]) < 5.0


def test_bounds_agree_with_direct_check(leaky):
    """A loop point outside the bounds meets the specs for every template point, one
    inside violates one (checked on the point's own template, directly)."""
    tmpl, nom = leaky
    b = bd.compute(tmpl, nom)
    rng = np.random.default_rng(0)
    g = (10 ** ((tmpl.mag - nom.mag[0]) / 20)) * np.exp(1j * np.radians(tmpl.phase - nom.phase[0]))
    delta = 20 * np.log10(np.abs(d.T_U(1j * tmpl.w) / d.T_L(1j * tmpl.w)))
    checked = 0
    for _ in range(60):
        j = rng.integers(tmpl.w.size)
        phi = b.phase[rng.integers(b.phase.size)]
        mag = rng.uniform(-30, 30)
        m = b.margin(j, phi, mag)
        L = 10 ** (mag / 20) * np.exp(1j * np.radians(phi)) * g[:, j]
        T, S = np.abs(L / (1 + L)), np.abs(1 / (1 + L))
        if m["stability"] > 0.3:
            assert T.max() <= d.STABILITY_SPEC
        if m["sensitivity"] > 0.3:
            assert S.max() <= d.SENSITIVITY_SPEC
        if m["tracking"] > 0.3:
            assert np.ptp(20 * np.log10(T)) <= delta[j] + 1e-9
        if m["stability"] < -0.3:
            assert T.max() > d.STABILITY_SPEC
            checked += 1
    assert checked > 0


def test_G_FTC_loop_near_its_bounds(leaky):
    tmpl, nom = leaky
    b = bd.compute(tmpl, nom)
    ph, mg = tp.nichols(d.G_FTC.num(), d.G_FTC.den(), tmpl.w)
    m = [b.worst_margin(j, nom.phase[0, j] + ph[j], nom.mag[0, j] + mg[j]) for j in range(4)]
    # the published design meets its bounds, touching the stability bound at 1 rad/s
    assert min(m) > -0.5 and m[1] < 1.0
    ph, mg = tp.nichols(d.G_N.num(), d.G_N.den(), tmpl.w)
    # G_N against the leaky bounds: the tracking (Eq 30) bound fails at low frequency
    assert b.margin(0, nom.phase[0, 0] + ph[0], nom.mag[0, 0] + mg[0])["tracking"] < -10


@pytest.mark.slow
def test_loop_shaping_lowers_hf_gain(tmp_path):
    from controllers import loopshape

    res = loopshape.design(out=tmp_path)
    G, F = loopshape.load_result(tmp_path / "loopshape.json")
    assert len(G.zeros) == 2 and len(G.poles) == 2 and G.n_int == 1
    assert res["hf_gain_db_at_100"] < res["hf_gain_db_at_100_G_FTC"] - 10.0
    ver = res["verification"]
    assert ver["stable"] and ver["plants"] == 87480
    assert ver["max_T"] <= d.STABILITY_SPEC and ver["max_S"] <= d.SENSITIVITY_SPEC
    assert ver["spread_excess_db"] < 0.01
    assert res["margins"]["phase_margin_deg"] > 40.0
