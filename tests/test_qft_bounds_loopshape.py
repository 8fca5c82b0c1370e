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


@pytest.fixture(scope="module")
def delivered():
    """The delivered loop-shaped pair verified with controllers.verify (full leaky grid,
    continuous and ZOH 1 ms; steps on the leaky vertex set), and G_FTC/F_FTC's misses."""
    from controllers import loopshape as ls
    from controllers import verify as v

    pset = u.design_set("FTC")
    ref = v.verify_frequency(pset, d.G_FTC, d.F_FTC, w=ls.W_TRACK)
    a = ls.assess(ls.G_LS, ls.F_LS, pset, u.vertices((0.0, 2.4e-11)), "LS")
    return a, ls.TrackingLimits.of(ref)


@pytest.mark.slow
def test_loop_shaped_pair_meets_every_spec(delivered):
    from controllers import loopshape as ls

    a, lim = delivered
    G, F = a.G, a.F
    # structures of Eqs 29 and 32
    assert (len(G.zeros), len(G.poles), G.n_int) == (2, 2, 1)
    assert (len(F.zeros), len(F.poles), F.n_int, F.gain) == (3, 3, 0, 1.0)
    # G_FTC/F_FTC's own misses, the accepted limits (docs/model.md: 0.67 dB, 0.85 dB)
    assert lim.below_TL_low == pytest.approx(0.67, abs=0.01)
    assert lim.above_TU == pytest.approx(0.85, abs=0.01)
    assert a.cont.n == a.zoh.n == 87480
    assert a.cont.stable and a.zoh.stable
    assert a.cont.worst_pole.value < 0.0 and a.zoh.worst_pole.value < 1.0
    for r in (a.cont, a.zoh):
        assert r.T.value <= d.STABILITY_SPEC and r.S.value <= d.SENSITIVITY_SPEC
    assert a.cont.worst["tracking"].value <= ls.EQ30_TOL_DB
    m = a.misses()
    assert m.below_TL_low <= lim.below_TL_low + ls.TRACK_TOL_DB
    assert m.below_TL_high <= lim.below_TL_high + ls.TRACK_TOL_DB
    assert m.above_TU <= lim.above_TU + ls.TRACK_TOL_DB
    assert a.steps.excess.size == 1536 and a.steps.tol == 0.01
    assert a.steps.n_outside == 0
    assert all(ok for *_, ok in ls.spec_checks(a, lim))
    # the point of it: clearly less high-frequency gain than G_FTC
    g, g0 = ls.gain_figures(G), ls.gain_figures(d.G_FTC)
    for k in ("db_at_10", "db_at_100", "max_db_above_10"):
        assert g[k] < g0[k] - 10.0, k
    assert ls.margins(G)["phase_margin_deg"] > 40.0


@pytest.mark.slow
def test_loop_shaped_G_needs_its_prefilter(delivered):
    """With the published F_FTC the new G leaves the step envelope: the time-domain
    check of the acceptance bites, and shape_prefilter is what fixes it."""
    from controllers import loopshape as ls
    from controllers import verify as v

    a, _ = delivered
    tc = v.verify_time(u.vertices((0.0, 2.4e-11)), a.G, d.F_FTC, tol=ls.STEP_TOL)
    assert tc.n_outside > 0 and tc.worst.value > 2 * a.steps.worst.value
