"""Nonlinear plant: equilibrium, quadrants, inputs, state, leakage and cavitation."""
import math

import pytest

from controllers.closed_loop import simulate
from model.params import NOMINAL
from model.plant import SIDE_A, SIDE_B, EHAPlant, derivatives, equilibrium


def test_starts_at_rest_in_static_equilibrium():
    plant = EHAPlant(NOMINAL)
    # Gravity assists extension, so at x = 0 the cap side sits at p_c (quadrant II).
    assert plant.side == SIDE_A and plant.quadrant == 2
    assert plant.p_a == NOMINAL.p_c
    M = NOMINAL.M
    assert plant.p_L * NOMINAL.A_a == pytest.approx(-M * NOMINAL.g, rel=1e-12)
    d = derivatives(NOMINAL, plant.x_p, plant.v_p, plant.p_a, plant.p_b, plant.omega_m,
                    0.0, 0.0, 0.0, plant.side, True)
    assert max(abs(v) for v in d) < 1e-6
    plant.advance(1.0)
    assert abs(plant.x_p) < 1e-12 and abs(plant.v_p) < 1e-12


def test_equilibrium_with_spring_and_leak_is_steady():
    p = NOMINAL.replace(x_p0=0.1)
    x, v, pa, pb, w, side = equilibrium(p, K_i=2.4e-11)
    assert side == SIDE_B and pb == p.p_c
    plant = EHAPlant(p, K_i=2.4e-11, u=w / p.K_m)
    plant.advance(2.0)
    assert plant.x_p == pytest.approx(0.1, abs=1e-9)
    assert plant.quadrant in (1, 4)


def test_quadrant_follows_motion_and_load_pressure():
    plant = EHAPlant(NOMINAL)
    plant.set_inputs(u=2.0)
    seen = []
    for _ in range(3000):
        plant.advance(1e-3)
        seen.append(plant.quadrant)
    # Extending from rest: II first (gravity assists), then I once k x > M g.
    assert seen[10] == 2 and seen[-1] == 1
    plant.set_inputs(u=-2.0)
    for _ in range(1000):  # the motor's time constant is 1/tau_m = 0.33 s
        plant.advance(1e-3)
    assert plant.v_p < 0 and plant.quadrant == 4


def test_saturation_limits_motor_speed():
    plant = EHAPlant(NOMINAL.replace(k=0.0))
    plant.set_inputs(u=100.0)
    plant.advance(3.0)
    assert plant.omega_m == pytest.approx(NOMINAL.K_m * NOMINAL.u_max, rel=1e-3)


@pytest.mark.parametrize("name", ["u", "K_i", "F_ext"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_inputs_are_rejected_with_their_name(name, value):
    plant = EHAPlant(NOMINAL)
    with pytest.raises(ValueError, match=f"input {name} must be finite"):
        plant.set_inputs(**{name: value})


def test_negative_leakage_and_bad_steps_are_rejected():
    plant = EHAPlant(NOMINAL)
    with pytest.raises(ValueError, match="input K_i must be >= 0"):
        plant.set_inputs(K_i=-1e-12)
    for dt in (0.0, -1e-3, math.nan):
        with pytest.raises(ValueError, match="step dt must be > 0"):
            plant.advance(dt)
    with pytest.raises(ValueError, match="input h_max must be >= 0"):
        EHAPlant(NOMINAL, h_max=-1.0)


def test_state_round_trip_is_bit_identical():
    a = EHAPlant(NOMINAL.replace(makeup="ratio"), K_i=1e-11)
    a.set_inputs(u=3.0)
    a.advance(0.5)
    saved = a.get_state()
    a.advance(0.5)
    after = a.get_state()
    b = EHAPlant(NOMINAL.replace(makeup="ratio"))
    b.set_state(saved)
    b.advance(0.5)
    assert b.get_state() == after


def _fine_and_coarse(p, u, T):
    """The plant after T [s] at constant u, stepped at 1 ms and at 10 ms outer steps."""
    fine, coarse = EHAPlant(p, u=u), EHAPlant(p, u=u)
    for _ in range(round(T / 1e-3)):
        fine.advance(1e-3)
    for _ in range(round(T / 1e-2)):
        coarse.advance(1e-2)
    return fine, coarse


def test_outer_step_split_does_not_change_result_beyond_integration_error():
    a, b = _fine_and_coarse(NOMINAL, 1.5, 1.0)
    assert abs(a.x_p - b.x_p) < 1e-9


@pytest.mark.parametrize(
    "x_ref, m_L, lpm",
    [(0.100, 300.0, 4.3), (0.150, 0.0, 8.6)],
)
def test_steady_leakage_at_full_fault(x_ref, m_L, lpm):
    # Held by the fault-tolerant loop at x_ref against 130 kN/m, charge makeup.
    res = simulate("FTC", NOMINAL.replace(m_L=m_L), T=20.0, r=x_ref, K_i=2.4e-11)
    assert res.x_p[-1] == pytest.approx(x_ref, abs=1e-4)
    assert res.Q_l_lpm[-1] == pytest.approx(lpm, abs=0.1)
    assert abs(res.Q_l_lpm[-1] - res.Q_l_lpm[-1000]) < 1e-3  # steady
    assert not res.cavitation


def test_ratio_law_cavitates_under_load_and_charge_does_not():
    p = NOMINAL.replace(m_L=0.0)
    ratio = simulate("FTC", p.replace(makeup="ratio"), T=10.0, r=0.15)
    charge = simulate("FTC", p, T=10.0, r=0.15)
    assert ratio.cavitation
    assert not charge.cavitation
    nominal = simulate("FTC", NOMINAL, T=10.0, r=0.1, K_i=2.4e-11)
    assert not nominal.cavitation


def test_cavitation_clamps_pressure_at_zero():
    p = NOMINAL.replace(makeup="ratio", m_L=0.0)
    plant = EHAPlant(p)
    plant.set_inputs(u=10.0)
    flagged = False
    for _ in range(3000):
        plant.advance(1e-3)
        flagged |= plant.cavitation
        assert plant.p_a >= 0.0 and plant.p_b >= 0.0
    assert flagged and plant.cavitation_count > 0


@pytest.mark.parametrize("makeup", ["charge", "ratio"])
def test_ideal_sign_logic_without_hysteresis(makeup):
    # p_hys = 0 is the article's ideal V2 logic; the loop must still hold the step
    # and the integrator must not lose time where the mode chatters.
    p = NOMINAL.replace(p_hys=0.0, makeup=makeup)
    res = simulate("FTC", p, T=20.0, r=0.1)
    assert res.t[-1] == pytest.approx(20.0, abs=1e-12)
    assert res.x_p[-1] == pytest.approx(0.1, abs=2e-4)
    a, b = _fine_and_coarse(p, 0.5, 2.0)
    assert a.t == pytest.approx(2.0, abs=1e-9) and abs(a.x_p - b.x_p) < 1e-8
