"""Verification of the article's designs over the 3-level Table 1 grid (docs/model.md,
the QFT designs)."""
import numpy as np
import pytest

from controllers import designs as d
from controllers import uncertainty as u
from controllers import verify as v


@pytest.fixture(scope="module")
def res_N():
    return v.verify_frequency(u.design_set("N"), d.G_N, d.F_N)


@pytest.fixture(scope="module")
def res_N_leak():
    return v.verify_frequency(u.design_set("N_leak"), d.G_N, d.F_N)


@pytest.fixture(scope="module")
def res_FTC():
    return v.verify_frequency(u.design_set("FTC"), d.G_FTC, d.F_FTC)


def _bands_below(r, name, w_max):
    return [b for b in r.bands[name] if b.lo < w_max]


def test_every_loop_stable(res_N, res_N_leak, res_FTC):
    for r in (res_N, res_N_leak, res_FTC):
        assert r.stable and r.n_unstable == 0
        assert r.worst_pole.value < -0.5  # slowest closed-loop pole [1/s]


def test_G_N_peaks(res_N, res_N_leak):
    assert res_N.T.value == pytest.approx(1.19, abs=0.01)
    assert res_N.S.value == pytest.approx(1.72, abs=0.01)
    assert res_N_leak.T.value == pytest.approx(res_N.T.value, abs=1e-6)


def test_G_FTC_peaks(res_FTC):
    assert res_FTC.T.value == pytest.approx(1.55, abs=0.01)
    assert res_FTC.S.value == pytest.approx(1.35, abs=0.01)
    assert res_FTC.T.value < d.STABILITY_SPEC and res_FTC.S.value < d.SENSITIVITY_SPEC


def test_G_FTC_tracking_below_30(res_FTC):
    # never above T_U below 30 rad/s; below T_L by at most 0.7 dB, only in 2..7 rad/s
    assert not _bands_below(res_FTC, "envelope:above", 30.0)
    low = _bands_below(res_FTC, "envelope:below", 30.0)
    assert len(low) == 1
    b = low[0]
    assert 2.0 < b.lo and b.hi < 7.0
    assert 0.5 < b.worst.value < 0.7


def test_resonance_exceeds_T_U_slightly(res_N, res_FTC):
    for r, expect in ((res_N, 0.71), (res_FTC, 0.85)):
        (b,) = r.bands["envelope:above"]
        assert 80.0 < b.worst.w < 90.0
        assert b.worst.value == pytest.approx(expect, abs=0.03)
        assert b.worst.value < 0.9


def test_eq30_spread(res_N, res_N_leak, res_FTC):
    assert not res_N.bands["tracking"] and not res_FTC.bands["tracking"]
    (b,) = res_N_leak.bands["tracking"]
    assert b.lo == res_N_leak.w[0] and b.hi == pytest.approx(0.68, abs=0.03)
    assert b.worst.value == pytest.approx(4.0, abs=0.3)
    (lo,) = [x for x in res_N_leak.bands["envelope:below"] if x.lo < 1.0]
    assert lo.worst.value == pytest.approx(4.0, abs=0.3)


def test_gain_ratio_fig6():
    r = lambda w: 20 * np.log10(abs(d.G_FTC(1j * w) / d.G_N(1j * w)))  # noqa: E731
    assert r(1.0) == pytest.approx(8.25, abs=0.1)
    assert r(10.0) == pytest.approx(25.8, abs=0.1)


@pytest.mark.parametrize("Ts", [0.001, 0.005])
@pytest.mark.parametrize("mode", ["zoh", "tustin"])
def test_discrete_N(res_N, Ts, mode):
    r = v.verify_frequency(u.design_set("N"), d.G_N, d.F_N, Ts=Ts, mode=mode)
    assert r.stable and r.worst_pole.value < 1.0
    assert abs(r.T.value / res_N.T.value - 1) < 0.01
    assert abs(r.S.value / res_N.S.value - 1) < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("Ts", [0.001, 0.005])
def test_discrete_FTC(res_FTC, Ts):
    r = v.verify_frequency(u.design_set("FTC"), d.G_FTC, d.F_FTC, Ts=Ts)
    assert r.stable
    assert abs(r.T.value / res_FTC.T.value - 1) < 0.01
    assert abs(r.S.value / res_FTC.S.value - 1) < 0.01


def test_random_sampling_finds_nothing_worse(res_FTC):
    r = v.verify_frequency(u.random(4000, seed=11), d.G_FTC, d.F_FTC)
    assert r.stable
    assert r.T.value <= res_FTC.T.value + 1e-3 and r.S.value <= res_FTC.S.value + 1e-3


def test_time_domain_envelope():
    leak = (0.0, 2.4e-11)
    ftc = v.verify_time(u.vertices(leak), d.G_FTC, d.F_FTC)
    assert ftc.n_outside == 0
    n0 = v.verify_time(u.vertices((0.0,)), d.G_N, d.F_N)
    assert n0.n_outside == 0
    s = u.vertices(leak)
    nl = v.verify_time(s, d.G_N, d.F_N)
    outside = nl.excess > nl.tol
    faulty = (s.values["K_i"] > 0) & (s.values["k"] > 0)
    np.testing.assert_array_equal(outside, faulty)
    # settles 24-36 % short of the step with the worst leak (docs/model.md: 24-36 mm of 100)
    assert 0.2 < nl.worst.value < 0.4


def test_cli_bad_input_one_line(capsys):
    assert v.main(["--design", "X", "--no-figures"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--design" in err[0]
    assert v.main(["--design", "N", "--ts", "-1", "--no-figures"]) == 2
