"""The envelope's ZOH responses are scipy.signal's to the bit.

cosim.checks computes the Markov parameters of the ZOH discretization by doubling and
caches them per process; these tests hold the result to the plain computation on
``scipy.signal.cont2discrete(..., method="zoh")`` and ``scipy.signal.fftconvolve``.
"""
import numpy as np
import pytest

from cosim import checks
from cosim.checks import LTI


def _old_response(lti, u, dt):
    """LTI.response as written on scipy.signal (the reference)."""
    from scipy import signal

    u = np.asarray(u, float)
    N = len(u)
    A, B, C, D = lti.state_space()
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, C, D), dt, method="zoh")
    P, Apow = Bd, Ad
    while P.shape[1] < N - 1:
        P = np.hstack([P, Apow @ P])
        Apow = Apow @ Apow
    g = (Cd @ P[:, :N - 1]).ravel()
    y = float(Dd[0, 0]) * u
    y[1:] += signal.fftconvolve(u, g)[:N - 1]
    return y


def _random_lti(rng):
    n = int(rng.integers(1, 6))
    poles = []
    while len(poles) < n:
        if n - len(poles) >= 2 and rng.random() < 0.5:
            w, z = 10 ** rng.uniform(-1, 3), rng.uniform(0.05, 0.99)
            poles += [complex(-z * w, w * np.sqrt(1 - z * z)), complex(-z * w, -w * np.sqrt(1 - z * z))]
        else:
            poles.append(-(10 ** rng.uniform(-1, 3)))
    zeros = [-(10 ** rng.uniform(-1, 3)) for _ in range(int(rng.integers(0, n + 1)))]
    return LTI(tuple(zeros), tuple(poles), float(10 ** rng.uniform(-1, 2)))


@pytest.mark.parametrize("seed", range(12))
def test_response_is_scipy_signals_to_the_bit(seed):
    rng = np.random.default_rng(seed)
    lti = _random_lti(rng)
    n = int(rng.integers(2, 5000))
    u = np.repeat(rng.uniform(-0.2, 0.2, 1 + n // 200), 200)[:n]
    dt = float(rng.choice([1e-3, 2e-3, 1e-2]))
    new, old = lti.response(u, dt), _old_response(lti, u, dt)
    assert new.view(np.int64).tolist() == old.view(np.int64).tolist()


def test_the_article_bounds_are_scipy_signals_to_the_bit():
    from cosim.presets import ENVELOPES

    t = np.arange(20001) * 1e-3
    r = np.where(t >= 1.0, 0.15, 0.0)
    found = 0
    for preset in ENVELOPES.values():
        for key in ("lower", "upper"):
            c = preset[key]
            lti = LTI.from_corners(c["gain"], c["zeros"], c["poles"])
            new, old = lti.response(r, 1e-3), _old_response(lti, r, 1e-3)
            assert new.view(np.int64).tolist() == old.view(np.int64).tolist()
            found += 1
    assert found >= 2


def test_cached_markov_parameters_give_the_same_bits():
    """The second response over the same grid reuses the discretization: same bits as
    scipy.signal's for another input, and the cache cannot be written to."""
    lti = LTI((-0.55,), (-0.9, -1.0, -1.0), 0.9 / 0.55)
    t = np.arange(5001) * 1e-3
    first = lti.response(np.where(t >= 1.0, 0.05, 0.0), 1e-3)
    u2 = np.where(t >= 2.0, 0.15, 0.0) + 0.01 * np.sin(t)
    second = lti.response(u2, 1e-3)
    assert (lti, 1e-3, 5001) in checks._MARKOV
    assert second.view(np.int64).tolist() == _old_response(lti, u2, 1e-3).view(np.int64).tolist()
    assert first.view(np.int64).tolist() == _old_response(lti, np.where(t >= 1.0, 0.05, 0.0), 1e-3).view(
        np.int64).tolist()
    with pytest.raises(ValueError):
        checks._MARKOV[(lti, 1e-3, 5001)][1][0] = 1.0
