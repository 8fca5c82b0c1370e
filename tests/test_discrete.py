"""Stdlib discretization and difference equations against python-control."""
import math
from fractions import Fraction

import control
import numpy as np
import pytest

from controllers import designs
from controllers.closed_loop import controller_for
from controllers.discrete import DifferenceEquation, TwoDofController, tustin

NAMES = ["G_N", "F_N", "G_FTC", "F_FTC", "T_U", "T_L"]


def _exact_tustin(num, den, Ts):
    """Tustin map in exact rational arithmetic (the float coefficients taken exactly)."""
    num = [Fraction(c) for c in num]
    den = [Fraction(c) for c in den]
    n = len(den) - 1
    c = 2 / Fraction(Ts)

    def power(p, k):
        out = [Fraction(1)]
        for _ in range(k):
            out = [a + b for a, b in zip(out + [0], [0] + [x * p[1] for x in out])]
        return out

    def mapped(poly):
        out = [Fraction(0)] * (n + 1)
        deg = len(poly) - 1
        for idx, coef in enumerate(poly):
            i = deg - idx
            term = np.polymul(power([1, -1], i), power([1, 1], n - i))
            for j, t in enumerate(term):
                out[j] += coef * c**i * t
        return out

    nz, dz = mapped(num), mapped(den)
    return [x / dz[0] for x in nz], [x / dz[0] for x in dz]


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("Ts", [1e-3, 5e-3])
def test_tustin_equals_exact_rational_map(name, Ts):
    c = getattr(designs, name)
    num, den = tustin(c.num(), c.den(), Ts)
    en, ed = _exact_tustin(c.num(), c.den(), Ts)
    scale_n = max(abs(float(x)) for x in en)
    assert max(abs(a - float(b)) for a, b in zip(num, en)) <= 1e-13 * scale_n
    assert max(abs(a - float(b)) for a, b in zip(den, ed)) <= 1e-13 * max(abs(float(x)) for x in ed)


@pytest.mark.parametrize("name", ["G_N", "F_N", "G_FTC", "F_FTC", "T_U"])
@pytest.mark.parametrize("Ts", [1e-3, 5e-3])
def test_tustin_agrees_with_python_control(name, Ts):
    # (For the 7th-order T_L python-control's state-space route loses ~2 digits of
    # its coefficients at 1 ms, so only the exact check above covers it.)
    c = getattr(designs, name)
    num, den = tustin(c.num(), c.den(), Ts)
    ref = control.c2d(designs.tf(name), Ts, "tustin")
    rn, rd = np.array(ref.num[0][0]), np.array(ref.den[0][0])
    rn, rd = rn / rd[0], rd / rd[0]
    rn = np.concatenate([np.zeros(len(rd) - len(rn)), rn])
    assert np.max(np.abs(np.array(num) - rn)) <= 1e-6 * np.max(np.abs(rn))
    assert np.max(np.abs(np.array(den) - rd)) <= 1e-6


def test_difference_equation_step_response_equals_python_control():
    Ts = 1e-3
    num, den = tustin(designs.F_FTC.num(), designs.F_FTC.den(), Ts)
    de = DifferenceEquation(num, den)
    y = [de.step(1.0) for _ in range(3000)]
    _, yr = control.forced_response(control.tf(num, den, Ts), T=np.arange(3000) * Ts, U=np.ones(3000))
    assert np.max(np.abs(np.array(y) - yr)) < 1e-9 * np.max(np.abs(yr))


def test_controller_without_saturation_is_exactly_G_times_F():
    # Linear (unsaturated) response to an error sequence equals the Tustin G.
    Ts = 1e-3
    c = controller_for("FTC", Ts=Ts, u_max=1e9)
    r = np.sin(np.arange(2000) * 0.01) * 0.01
    u = np.array([c.sample(ri, 0.0) for ri in r])
    # Reference: python-control simulating F, then the unsplit Tustin G, in series.
    t = np.arange(2000) * Ts
    F = control.tf(*tustin(designs.F_FTC.num(), designs.F_FTC.den(), Ts), Ts)
    G = control.tf(*tustin(designs.G_FTC.num(), designs.G_FTC.den(), Ts), Ts)
    _, r_f = control.forced_response(F, T=t, U=r)
    _, ref = control.forced_response(G, T=t, U=r_f)
    assert np.max(np.abs(u - ref)) < 1e-6 * np.max(np.abs(ref))


def test_corner_form_values():
    # |G_FTC/G_N| in dB at 1 and 10 rad/s (docs/model.md, section 5).
    ratio = lambda w: 20 * math.log10(abs(designs.G_FTC(1j * w) / designs.G_N(1j * w)))  # noqa: E731
    assert ratio(1.0) == pytest.approx(8.25, abs=0.05)
    assert ratio(10.0) == pytest.approx(25.8, abs=0.05)
    assert designs.F_N(1e9j).real == pytest.approx(6.25, rel=1e-6)


def test_updates_only_at_multiples_of_Ts():
    c = controller_for("FTC", Ts=1e-3)
    assert c.advance(0.0, 0.0025, 0.1, 0.0) == 3  # t = 0, 1, 2 ms
    assert c.advance(0.0025, 0.0005, 0.1, 0.0) == 0  # [2.5, 3) ms holds no sample
    assert c.advance(0.003, 0.0004, 0.1, 0.0) == 1  # t = 3 ms
    assert c.advance(0.0034, 0.0006, 0.1, 0.0) == 0  # 4 ms is the next interval's start
    assert c.advance(0.004, 0.001, 0.1, 0.0) == 1


def test_anti_windup_recovers_without_overshoot_from_saturation():
    # Integrating design held against a saturated actuator: without anti-windup the
    # integrator state grows without bound and u stays saturated long after e flips.
    c = controller_for("FTC", Ts=1e-3, u_max=1.0)
    for _ in range(20000):
        c.sample(0.1, 0.0)  # plant blocked: e > 0 for 20 s
    assert c.u == 1.0
    steps = 0
    while c.sample(0.0, 0.1) > 0.0:  # error reverses
        steps += 1
    assert steps < 50  # leaves saturation within ~ the controller's own time scales
    # The integrator state stays at the limit instead of winding up.
    assert abs(c.get_state()["I"][0][0]) <= 1.0 + 1e-12


def test_rejects_bad_sample_time():
    for Ts in (0.0, -1e-3, math.nan):
        with pytest.raises(ValueError, match="Ts must be > 0"):
            TwoDofController(([1.0], [1.0, 1.0]), ([1.0], [1.0]), Ts)


@pytest.mark.parametrize("discrete", [False, True])
def test_biproper_pi_controller_is_exact_and_does_not_wind_up(discrete):
    Ts = 1e-3
    G = ([2.0, 2.0], [1.0, 0.0])  # 2 (s + 1) / s
    F = ([1.0], [1.0])
    if discrete:
        G = tustin(*G, Ts)
    c = TwoDofController(G, F, Ts, u_max=1e9, discrete=discrete)
    ref = DifferenceEquation(*tustin([2.0, 2.0], [1.0, 0.0], Ts))
    e = np.sin(np.arange(500) * 0.05)
    got = [c.sample(x, 0.0) for x in e]
    want = [ref.step(x) for x in e]
    assert np.max(np.abs(np.array(got) - want)) < 1e-9
    sat = TwoDofController(G, F, Ts, u_max=1.0, discrete=discrete)
    for _ in range(5000):
        sat.sample(1.0, 0.0)
    assert sat.u == 1.0
    assert sat.sample(-0.2, 0.0) < 1.0  # leaves saturation at once when e reverses


def _states(c):
    s = c.get_state()
    return [*s["G0"], *(z for i in s["I"] for z in i), *s["F"]]


def _integrating_and_plain():
    """(name, G, F, discrete) cases: the two designs, a double integrator, a lag,
    a biproper PI given discrete, all at Ts = 1 ms."""
    Ts = 1e-3
    cases = []
    for key in ("N", "FTC"):
        G, F = designs.DESIGNS[key]
        cases.append((key, (G.num(), G.den()), (F.num(), F.den()), False))
    cases.append(("double", ([50.0, 10.0], [0.01, 1.0, 0.0, 0.0]), ([1.0], [0.1, 1.0]), False))
    cases.append(("pi_z", tustin([2.0, 2.0], [1.0, 0.0], Ts), ([1.0], [1.0]), True))
    cases.append(("lag", ([3.0], [0.5, 1.0]), ([1.0], [0.2, 1.0]), False))
    return cases


@pytest.mark.parametrize("name, G, F, discrete", _integrating_and_plain())
def test_preset_holds_the_steady_state(name, G, F, discrete):
    """With r = y = r_init held the preset controller outputs u_init and stays put."""
    c = TwoDofController(G, F, 1e-3, u_max=10.0, discrete=discrete)
    has_integrator = bool(c._I)
    r0 = 0.15
    c.preset(r0, 2.5 if has_integrator else 0.0)
    u0 = c.u  # 2.5 exactly, or G(0) e with e = F(1) r - r = O(1e-13)
    assert u0 == 2.5 if has_integrator else abs(u0) < 1e-8
    before = _states(c)
    for k in range(5):
        assert abs(c.sample(r0, r0) - u0) <= 1e-12, (name, k)
        assert np.max(np.abs(np.subtract(_states(c), before))) <= 1e-12, (name, k)
    # Beyond that, steady up to the rounding of the coefficients: F(1) - 1 is 6e-9 for
    # F_FTC at 1 ms (poles within 2e-3 of z = 1), so r_f creeps to F(1) r over F's time
    # constant and an integrating G ramps u at G0(0) (F(1) - 1) r (7e-8 V/s for FTC).
    drift = abs(c._G0.dc_gain() * (c._F.dc_gain() - 1.0) * r0)
    T = 2.0
    for _ in range(int(T / c.Ts)):
        assert abs(c.sample(r0, r0) - u0) <= 1.5 * drift * (T if has_integrator else 1.0) + 1e-12
    if not has_integrator:
        with pytest.raises(ValueError, match="cannot be held.*no integrator"):
            c.preset(r0, 1.0)


def test_preset_at_zero_is_the_fresh_controller_and_refuses_bad_values():
    G, F = designs.DESIGNS["FTC"]
    fresh = TwoDofController((G.num(), G.den()), (F.num(), F.den()), 1e-3, u_max=10.0)
    c = TwoDofController((G.num(), G.den()), (F.num(), F.den()), 1e-3, u_max=10.0)
    c.preset(0.0, 0.0)
    assert [math.copysign(1.0, x) for x in _states(c)] == [1.0] * len(_states(c))
    assert c.get_state() == fresh.get_state()
    for r, u, what in ((0.0, 11.0, "u_max"), (math.nan, 0.0, "finite"), (0.0, math.inf, "finite")):
        with pytest.raises(ValueError, match=what):
            c.preset(r, u)


def _worst_start(c, scale, rng):
    """Inputs and states of magnitude ``scale`` (random signs), the state set in place."""
    lists = c._lists
    for z in lists:
        z[:] = [float(v) for v in scale * rng.choice([-1.0, 1.0], size=len(z))]
    return tuple(float(v) for v in scale * rng.choice([-1.0, 1.0], size=2))


@pytest.mark.parametrize("name, G, F, discrete", _integrating_and_plain())
def test_no_overflow_within_the_fast_guard_bound(name, G, F, discrete):
    """From inputs and states whose hypot is at the bound, two samples (what a step of
    at most Ts can run) stay finite, saturated or not: the bound's derivation holds."""
    rng = np.random.default_rng(7)
    for u_max in (10.0, math.inf):
        c = TwoDofController(G, F, 1e-3, u_max=u_max, discrete=discrete)
        assert c._safe > 1e100  # the designs' coefficients leave a wide margin
        n = sum(len(z) for z in c._lists) + 2
        for _ in range(200):
            r, y = _worst_start(c, c._safe / math.sqrt(n), rng)
            assert c._norm(r, y) <= c._safe * (1 + 1e-12)
            for _ in range(2):
                c.sample(r, y)
            assert all(map(math.isfinite, [*_states(c), c.u, c.r_f, c.e])), name


def test_fast_guard_bound_is_zero_for_coefficients_beyond_any():
    c = TwoDofController(([1e200], [1.0, 1.0]), ([1.0], [1.0]), 1e-3)
    assert c._safe == 0.0  # every step then takes the snapshot path


@pytest.mark.parametrize("name, G, F, discrete", _integrating_and_plain())
@pytest.mark.parametrize("h", [1e-3, 4e-4, 3e-3])
def test_advance_guarded_equals_advance_bit_for_bit(name, G, F, discrete, h):
    """Within the bound (no snapshot), beyond it (snapshot) and for h > Ts: the same
    state as ``advance``; an overflowing step is refused with the state kept."""
    rng = np.random.default_rng(3)
    for scale in (1.0, 1e3, 1e250, 1e307):
        a = TwoDofController(G, F, 1e-3, u_max=10.0, discrete=discrete)
        b = TwoDofController(G, F, 1e-3, u_max=10.0, discrete=discrete)
        t, refused = 0.0, False
        for k in range(60):
            r, y = (scale * float(v) for v in rng.standard_normal(2))
            before = a.get_state()
            ok = a.advance_guarded(t, h, r, y)
            if ok:
                b.advance(t, h, r, y)
                assert a.get_state() == b.get_state(), (name, scale, k)
            else:  # only where advance would overflow
                b.advance(t, h, r, y)
                assert not all(map(math.isfinite, _states(b) + [b.u, b.r_f, b.e]))
                assert a.get_state() == before
                refused = True
                break
            t += h
        # at 1e307 the large-gain designs overflow (r_f - y, G0): the refusal ran
        assert refused == (scale == 1e307 and name in ("N", "FTC", "double")), (name, scale)
