"""The plant's RK4 integrator against a tight scipy reference (tests/reference.py).

Bounds, with what they measure today: 1e-9 m open loop through all four quadrants over
15 s (5.5e-10 m), 2e-9 m in the closed loop with the ratio law and a leakage ramp over
15 s (1.2e-9 m), 1e-9 m at the stiffest corner of Table 1 (4.8e-10 m), where the
sub-step length is ``SUBSTEP_FRACTION`` of the fastest time scale (four sub-steps per
1 ms step): a fraction of 0.4 gives 1.2e-9 m there, 0.6 gives 4.9e-6 m.
"""
import math

import numpy as np
import pytest

from controllers.closed_loop import controller_for
from model.params import NOMINAL, RANGES
from model.plant import SIDE_A, SIDE_B, SUBSTEP_FRACTION, EHAPlant, derivatives, fastest_rate
from tests.reference import sampled_loop

TS = 1e-3


def _run_plant(p, n, control, K_i=lambda t: 0.0):
    plant = EHAPlant(p, K_i=K_i(0.0))
    xs = [plant.x_p]
    modes = set()
    for i in range(n):
        plant.set_inputs(u=control(i, plant.x_p), K_i=K_i(i * TS))
        plant.advance(TS)
        xs.append(plant.x_p)
        modes.add(plant.quadrant)
    return np.array(xs), modes


@pytest.mark.slow
def test_open_loop_through_all_quadrants_matches_solve_ivp():
    # A softer spring lets gravity win while retracting (quadrant III).
    p = NOMINAL.replace(K_i=1.2e-11, k=30e3)
    n = 15000

    def u(i, x):
        return 2.0 * math.sin(2 * math.pi * 0.3 * i * TS) + 0.3

    ref = sampled_loop(p, n, TS, u, K_i=lambda t: 1.2e-11)
    xs, modes = _run_plant(p, n, u, K_i=lambda t: 1.2e-11)
    assert modes == {1, 2, 3, 4}
    assert np.max(np.abs(xs - ref)) < 1e-9


@pytest.mark.slow
def test_closed_loop_ratio_law_matches_solve_ivp():
    # The ratio law also switches on the sign of v_p; G_FTC at 1 ms, 100 mm step,
    # leakage ramped in over the run.
    p = NOMINAL.replace(makeup="ratio")
    n = 15000
    leak = lambda t: 2.4e-11 * min(t / 10.0, 1.0)  # noqa: E731

    def make():
        c = controller_for("FTC", TS)
        return lambda i, x: c.sample(0.1, x)

    ref = sampled_loop(p, n, TS, make(), K_i=leak)
    xs, _ = _run_plant(p, n, make(), K_i=leak)
    assert abs(xs[-1] - 0.1) < 1e-3  # the loop holds the step
    assert np.max(np.abs(xs - ref)) < 2e-9


def test_stiffest_corner_matches_solve_ivp():
    """m_L = 0 and C at its Table 1 minimum: the fastest dynamics, where the sub-step
    length (SUBSTEP_FRACTION of the fastest time scale) decides the accuracy."""
    p = NOMINAL.replace(m_L=RANGES["m_L"][0], C=RANGES["C"][0], K_i=1.2e-11, k=30e3)
    assert (p.m_L, p.C) == (0.0, 2.2e-12)
    # the sub-step is the fraction's (no h_max): 4 per 1 ms step at 0.3
    assert EHAPlant(p, K_i=1.2e-11).substep() == SUBSTEP_FRACTION / fastest_rate(p, 1.2e-11)
    n = 1000

    def u(i, x):
        return 2.0 * math.sin(2 * math.pi * 0.3 * i * TS) + 0.3

    ref = sampled_loop(p, n, TS, u, K_i=lambda t: 1.2e-11)
    xs, modes = _run_plant(p, n, u, K_i=lambda t: 1.2e-11)
    assert modes == {1, 2}
    assert np.max(np.abs(xs - ref)) < 1e-9


@pytest.mark.parametrize("makeup", ["charge", "ratio"])
@pytest.mark.parametrize("side, extending", [(SIDE_A, True), (SIDE_A, False), (SIDE_B, True), (SIDE_B, False)])
def test_the_stepper_is_rk4_on_derivatives(makeup, side, extending):
    p = NOMINAL.replace(makeup=makeup, m_L=150.0)
    plant = EHAPlant(p, K_i=1.7e-11, F_ext=123.0)
    plant.set_inputs(u=2.5)
    y = (0.03, 0.02 if extending else -0.02, 2.1e6, 1.3e6, 9.0)
    h = 2e-4
    got = plant._rk4(y, h, 2.5, side, extending)

    def f(z):
        return np.array(derivatives(p, *z, 2.5, 1.7e-11, 123.0, side, extending))

    z = np.array(y)
    k1 = f(z)
    k2 = f(z + h / 2 * k1)
    k3 = f(z + h / 2 * k2)
    k4 = f(z + h * k3)
    want = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert np.allclose(got, want, rtol=1e-13, atol=0.0)


def test_the_plant_has_one_right_hand_side(monkeypatch):
    """EHAPlant steps model.plant.derivatives itself: a changed right-hand side there
    changes the trajectory, and the stepper calls it four times per RK4 step."""
    import model.plant as mp

    calls = []
    real = mp.derivatives

    def counted(*args):
        calls.append(args[-2:])
        return real(*args)

    plant = EHAPlant(NOMINAL, K_i=2e-11)
    plant.set_inputs(u=1.0)
    monkeypatch.setattr(mp, "derivatives", counted)
    plant.advance(1e-3)
    assert len(calls) == 4 * math.ceil(1e-3 / plant.substep() - 1e-9)
    x_ref = plant.x_p

    def stiffer(p, x, *rest):
        d = real(p, x, *rest)
        return (d[0], d[1] + 1.0, *d[2:])

    monkeypatch.setattr(mp, "derivatives", stiffer)
    other = EHAPlant(NOMINAL, K_i=2e-11)
    other.set_inputs(u=1.0)
    other.advance(1e-3)
    assert other.x_p != x_ref


def test_the_switch_thresholds_are_the_reference_ones():
    """tests/reference.py and the plant read the V2 thresholds from switch_threshold."""
    import inspect

    from model.plant import switch_threshold
    from tests import reference

    p = NOMINAL.replace(p_hys=8e3)
    assert (switch_threshold(p, SIDE_A), switch_threshold(p, SIDE_B)) == (4e3, -4e3)
    assert "switch_threshold(p, side)" in inspect.getsource(reference.sampled_loop)


def test_leakage_law_is_the_one_named():
    """derivatives, equilibrium and EHAPlant.Q_l use model.plant.leakage_flow: replacing
    the law changes all three."""
    import model.plant as mp

    p = NOMINAL.replace(k=130e3)
    plant = EHAPlant(p, K_i=2e-11)
    before = (mp.derivatives(p, 0.0, 0.0, 3e6, 1e6, 0.0, 0.0, 2e-11, 0.0, SIDE_B, True),
              mp.equilibrium(p, K_i=2e-11), plant.Q_l)
    assert before[2] == 2e-11 * (plant.p_a - plant.p_b)
    orig = mp.leakage_flow
    try:
        mp.leakage_flow = lambda K_i, pa, pb: 2.0 * orig(K_i, pa, pb)
        after = (mp.derivatives(p, 0.0, 0.0, 3e6, 1e6, 0.0, 0.0, 2e-11, 0.0, SIDE_B, True),
                 mp.equilibrium(p, K_i=2e-11), plant.Q_l)
    finally:
        mp.leakage_flow = orig
    assert after[0][2] != before[0][2] and after[0][3] != before[0][3]
    assert after[1][4] == 2.0 * before[1][4]
    assert after[2] == 2.0 * before[2]
