"""Linear plants X_p(s)/U(s) of the single-rod EHA (MODEL.md section 4).

``P1``..``P4`` are the article's printed transfer functions (Eqs 14-23) as
python-control ``TransferFunction`` objects of a parameter set, with ``K_i`` taken
from the set. ``linearize`` builds the state-space model of the nonlinear plant's
right-hand side (``model.plant.derivatives``) in a fixed mode by a numerical
Jacobian; the tests check that it reproduces P1-P4.

Analysis only (needs numpy and python-control); the FMUs do not import it.
"""
from __future__ import annotations

import control
import numpy as np

from .params import NOMINAL, EHAParams
from .plant import SIDE_A, SIDE_B, derivatives, equilibrium

#: Which printed plant each makeup law's linearization gives in quadrants I-IV.
QUADRANT_PLANTS = {"ratio": (1, 2, 3, 4), "charge": (4, 3, 3, 4)}


def _coeffs_P(p: EHAParams, i: int) -> tuple[list[float], list[float]]:
    """(num, den) of P_i in s, highest power first, from Eqs 14-23."""
    a, K_i, C, k, f = p.alpha, p.K_i, p.C, p.k, p.f
    M, A_a = p.m_rod + p.m_L, p.A_a
    gain = A_a * p.V_d * p.tau_m * p.K_m
    motor = [1.0, p.tau_m]
    if i == 1:
        A1 = k * C + (1 + a) * f * K_i + (1 + a**2) * A_a**2
        B1 = f * C + (1 + a) * M * K_i
        num = [(1 + a**2) * gain]
        den = [M * C, B1, A1, (1 + a) * k * K_i]
    elif i == 2:
        A2 = a * k * C + (1 + a) * f * K_i + a * (1 + a**2) * A_a**2
        B2 = a * f * C + (1 + a) * M * K_i
        num = [(1 + a**2) * gain]
        den = [a * M * C, B2, A2, (1 + a) * k * K_i]
    elif i == 3:
        K_a = p.K_a
        A3 = f * K_a * K_i + 2 * k * C * K_i + k * C * K_a + (1 - a) ** 2 * A_a**2 * K_i + a**2 * A_a**2 * K_a
        B3 = M * K_a * K_i + 2 * f * C * K_i + f * C * K_a + k * C**2 + (1 + a**2) * C * A_a**2
        C3 = 2 * M * C * K_i + M * C * K_a + f * C**2
        num = [(1 + a) * C * gain, a * K_a * gain]
        den = [M * C**2, C3, B3, A3, k * K_a * K_i]
    elif i == 4:
        K_b = p.K_b
        A4 = f * K_b * K_i + 2 * k * C * K_i + k * C * K_b + (1 - a) ** 2 * A_a**2 * K_i + A_a**2 * K_b
        B4 = M * K_b * K_i + 2 * f * C * K_i + f * C * K_b + k * C**2 + (1 + a**2) * C * A_a**2
        C4 = 2 * M * C * K_i + M * C * K_b + f * C**2
        num = [(1 + a) * C * gain, K_b * gain]
        den = [M * C**2, C4, B4, A4, k * K_b * K_i]
    else:
        raise ValueError(f"plant index must be 1-4, got {i!r}")
    return num, list(np.polymul(motor, den))


def P(i: int, p: EHAParams = NOMINAL) -> control.TransferFunction:
    """The article's printed plant P_i (i = 1..4) for parameter set p [m/V]."""
    num, den = _coeffs_P(p, i)
    return control.tf(num, den)


def P1(p: EHAParams = NOMINAL) -> control.TransferFunction:
    """Quadrant I, ratio makeup, Eqs 14-15."""
    return P(1, p)


def P2(p: EHAParams = NOMINAL) -> control.TransferFunction:
    """Quadrant II, ratio makeup, Eqs 16-17."""
    return P(2, p)


def P3(p: EHAParams = NOMINAL) -> control.TransferFunction:
    """Quadrant III (cap side joined), Eqs 19-20."""
    return P(3, p)


def P4(p: EHAParams = NOMINAL) -> control.TransferFunction:
    """Quadrant IV (rod side joined), Eqs 22-23."""
    return P(4, p)


def quadrant_mode(quadrant: int) -> tuple[int, bool]:
    """(V2 side, extending) of an article quadrant 1-4."""
    return {1: (SIDE_B, True), 2: (SIDE_A, True), 3: (SIDE_A, False), 4: (SIDE_B, False)}[quadrant]


def linearize(p: EHAParams = NOMINAL, quadrant: int = 1, x_op=None) -> control.StateSpace:
    """Jacobian linearization of the nonlinear plant in the mode of ``quadrant``.

    States (x_p, v_p, p_a, p_b, omega_m), input u [V], output x_p [m]. The makeup
    law and K_i come from ``p``. ``x_op`` (5 states) defaults to the static
    equilibrium at p.x_p0; within a mode the dynamics are affine, so the result does
    not depend on it.
    """
    side, extending = quadrant_mode(quadrant)
    if x_op is None:
        x_op = equilibrium(p, K_i=p.K_i)[:5]
    x_op = np.asarray(x_op, dtype=float)
    scale = np.array([1e-3, 1e-3, 1e4, 1e4, 1.0])

    def f(x, u):
        return np.array(derivatives(p, *x, u, p.K_i, 0.0, side, extending))

    A = np.empty((5, 5))
    for j in range(5):
        d = np.zeros(5)
        d[j] = scale[j]
        A[:, j] = (f(x_op + d, 0.0) - f(x_op - d, 0.0)) / (2 * scale[j])
    B = ((f(x_op, 1.0) - f(x_op, -1.0)) / 2.0).reshape(5, 1)
    Cm = np.array([[1.0, 0, 0, 0, 0]])
    return control.ss(A, B, Cm, np.zeros((1, 1)))


def printed_plant_for(p: EHAParams, quadrant: int) -> int:
    """Index of the printed plant that ``linearize(p, quadrant)`` must reproduce."""
    return QUADRANT_PLANTS[p.makeup][quadrant - 1]
