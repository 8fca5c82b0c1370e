"""Linearization of the nonlinear plant against the printed P1-P4 (docs/model.md, linear plants)."""
import itertools

import numpy as np
import pytest

from model.linear import QUADRANT_PLANTS, P, linearize, printed_plant_for
from model.params import NOMINAL, RANGES

W = np.logspace(-2, 3.5, 40)  # rad/s
# Parameters that enter the transfer functions (x_p0, p_c, g, u_max, p_hys do not).
VERTEX_NAMES = ("tau_m", "K_m", "C", "m_rod", "m_L", "f", "k", "K_a", "K_b", "K_i")


def _max_rel_error(p, quadrant):
    lin = linearize(p, quadrant)(1j * W)
    ref = P(printed_plant_for(p, quadrant), p)(1j * W)
    return float(np.max(np.abs(lin - ref) / np.abs(ref)))


@pytest.mark.parametrize("makeup", ["ratio", "charge"])
@pytest.mark.parametrize("K_i", [0.0, 1.2e-11, 2.4e-11])
@pytest.mark.parametrize("quadrant", [1, 2, 3, 4])
def test_nominal_linearization_matches_printed_plant(makeup, K_i, quadrant):
    p = NOMINAL.replace(makeup=makeup, K_i=K_i)
    assert _max_rel_error(p, quadrant) < 1e-6


def test_quadrant_plant_map():
    assert QUADRANT_PLANTS == {"ratio": (1, 2, 3, 4), "charge": (4, 3, 3, 4)}


@pytest.mark.slow
@pytest.mark.parametrize("makeup", ["ratio", "charge"])
def test_linearization_matches_at_every_vertex(makeup):
    worst = 0.0
    count = 0
    for values in itertools.product(*(RANGES[n] for n in VERTEX_NAMES)):
        p = NOMINAL.replace(makeup=makeup, **dict(zip(VERTEX_NAMES, values)))
        for q in (1, 2, 3, 4):
            worst = max(worst, _max_rel_error(p, q))
            count += 1
    assert count == 2 ** len(VERTEX_NAMES) * 4
    assert worst < 1e-6


def test_integrator_present_only_without_leak_or_spring():
    # K_i = 0: every P_i has a pole at s = 0; K_i > 0 and k > 0: type 0.
    for i in (1, 2, 3, 4):
        den0 = P(i, NOMINAL).den[0][0]
        assert den0[-1] == 0.0
        den = P(i, NOMINAL.replace(K_i=2.4e-11)).den[0][0]
        assert den[-1] > 0.0


@pytest.mark.parametrize("seed", [0, 1])
def test_uncertainty_set_matches_linearized_nonlinear_plant(seed):
    """The QFT toolkit's plants are the nonlinear plant's: the Jacobian of
    model.plant.derivatives (ratio law, the mode of each member's quadrant) has the
    frequency response of controllers.uncertainty's members at random points of Table 1
    with leakage, so a change to the physics cannot leave the toolkit on the old plant."""
    from controllers import uncertainty as u

    s = u.random(24, seed=seed)
    P = s.freqresp(W)
    assert set(s.quadrant) == {1, 2, 3, 4}
    for i in range(len(s)):
        p, q = s.member(i)
        lin = linearize(p.replace(makeup="ratio"), q)(1j * W)
        np.testing.assert_allclose(lin, P[i], rtol=1e-6)


def test_printed_coefficients_one_and_many_agree():
    """P(i, p) and the vectorized printed_coefficients are the same formulas."""
    from model.linear import PLANT_PARAMETERS, printed_coefficients

    rng = np.random.default_rng(4)
    rows = [{n: rng.uniform(*RANGES[n]) for n in PLANT_PARAMETERS} for _ in range(8)]
    quads = np.array([1, 2, 3, 4, 1, 2, 3, 4])
    num, den = printed_coefficients({n: np.array([r[n] for r in rows]) for n in PLANT_PARAMETERS},
                                    quads)
    for r, q, nu, de in zip(rows, quads, num, den):
        tf = P(int(q), NOMINAL.replace(**r))
        np.testing.assert_array_equal(tf.num[0][0], np.trim_zeros(nu, "f"))
        np.testing.assert_array_equal(tf.den[0][0], np.trim_zeros(de, "f"))
    with pytest.raises(ValueError, match="plant index must be 1-4"):
        printed_coefficients(rows[0], [5])
