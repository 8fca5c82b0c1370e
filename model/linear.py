"""Linear plants X_p(s)/U(s) of the single-rod EHA (docs/model.md, linear plants).

``printed_coefficients`` is the one place the article's printed transfer functions
P1-P4 (Eqs 14-23) are written down: vectorized over many parameter sets, it serves
``P``/``P1``..``P4`` here (python-control ``TransferFunction`` objects of one
parameter set) and the QFT toolkit's uncertainty sets
(``controllers.uncertainty.PlantSet.coefficients``). ``linearize`` builds the
state-space model of the nonlinear plant's right-hand side
(``model.plant.derivatives``) in a fixed mode by a numerical Jacobian; the tests
check that it reproduces P1-P4, for the nominal set, every Table 1 vertex and random
members of the uncertainty sets.

Analysis only (needs numpy; python-control for ``P`` and ``linearize``); the FMUs do
not import it.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from .params import NOMINAL, EHAParams
from .plant import SIDE_A, SIDE_B, derivatives, equilibrium

if TYPE_CHECKING:  # python-control is imported where it is used (slow to import)
    import control

__all__ = [
    "PLANT_PARAMETERS", "QUADRANT_PLANTS", "P", "P1", "P2", "P3", "P4", "linearize",
    "printed_coefficients", "printed_plant_for", "quadrant_mode",
]

#: Which printed plant each makeup law's linearization gives in quadrants I-IV.
QUADRANT_PLANTS = {"ratio": (1, 2, 3, 4), "charge": (4, 3, 3, 4)}
#: Parameters that may vary member by member in ``printed_coefficients``; the others
#: (V_d, A_a, alpha) come from its ``base`` set.
PLANT_PARAMETERS = ("tau_m", "K_m", "C", "m_rod", "m_L", "f", "k", "K_a", "K_b", "K_i")


def printed_coefficients(values: Mapping[str, np.ndarray], quadrant,
                         base: EHAParams = NOMINAL) -> tuple[np.ndarray, np.ndarray]:
    """Numerators and denominators of the printed P1-P4 (Eqs 14-23) of many plants.

    Parameters
    ----------
    values : mapping of str to array_like
        One array of shape (n,) (or a scalar) per name of ``PLANT_PARAMETERS``, in SI
        units (``model.params.UNITS``): tau_m [1/s], K_m [rad/(s V)], C [m3/Pa],
        m_rod, m_L [kg], f [N s/m], k [N/m], K_a, K_b, K_i [m3/(s Pa)].
    quadrant : array_like of int
        Article quadrant 1-4 of each plant, shape (n,): P_quadrant is evaluated.
    base : EHAParams
        Supplies the fixed parameters V_d [m3/rad], A_a [m2] and alpha [1].

    Returns
    -------
    num : ndarray, shape (n, 2)
        Numerator of X_p(s)/U(s) [m/V], highest power of s first.
    den : ndarray, shape (n, 6)
        Denominator, ``(s + tau_m) * inner(s)`` with the printed inner polynomial of
        degree 3 (P1, P2: leading coefficient 0) or 4 (P3, P4).
    """
    q = np.asarray(quadrant, dtype=np.int64).reshape(-1)
    n = q.size
    v = {k: np.broadcast_to(np.asarray(values[k], dtype=float), (n,)) for k in PLANT_PARAMETERS}
    bad = ~np.isin(q, (1, 2, 3, 4))
    if bad.any():
        raise ValueError(f"plant index must be 1-4, got {q[bad][0]!r}")
    a, A = base.alpha, base.A_a
    tau, Km, C, M = v["tau_m"], v["K_m"], v["C"], v["m_rod"] + v["m_L"]
    f, k, Ki = v["f"], v["k"], v["K_i"]
    gain = A * base.V_d * tau * Km
    num = np.zeros((n, 2))
    inner = np.zeros((n, 5))

    m = q == 1  # Eqs 14-15
    num[m, 1] = (1 + a**2) * gain[m]
    inner[m, 1] = M[m] * C[m]
    inner[m, 2] = f[m] * C[m] + (1 + a) * M[m] * Ki[m]
    inner[m, 3] = k[m] * C[m] + (1 + a) * f[m] * Ki[m] + (1 + a**2) * A**2
    inner[m, 4] = (1 + a) * k[m] * Ki[m]

    m = q == 2  # Eqs 16-17
    num[m, 1] = (1 + a**2) * gain[m]
    inner[m, 1] = a * M[m] * C[m]
    inner[m, 2] = a * f[m] * C[m] + (1 + a) * M[m] * Ki[m]
    inner[m, 3] = a * k[m] * C[m] + (1 + a) * f[m] * Ki[m] + a * (1 + a**2) * A**2
    inner[m, 4] = (1 + a) * k[m] * Ki[m]

    for quad, name, area in ((3, "K_a", a**2 * A**2), (4, "K_b", A**2)):
        m = q == quad  # Eqs 19-20 (K_a) and 22-23 (K_b)
        Kx = v[name][m]
        Cm, Mm, fm, km, Kim = C[m], M[m], f[m], k[m], Ki[m]
        num[m, 0] = (1 + a) * Cm * gain[m]
        num[m, 1] = (a if quad == 3 else 1.0) * Kx * gain[m]
        inner[m, 0] = Mm * Cm**2
        inner[m, 1] = 2 * Mm * Cm * Kim + Mm * Cm * Kx + fm * Cm**2
        inner[m, 2] = (Mm * Kx * Kim + 2 * fm * Cm * Kim + fm * Cm * Kx + km * Cm**2
                       + (1 + a**2) * Cm * A**2)
        inner[m, 3] = (fm * Kx * Kim + 2 * km * Cm * Kim + km * Cm * Kx
                       + (1 - a) ** 2 * A**2 * Kim + area * Kx)
        inner[m, 4] = km * Kx * Kim

    den = np.zeros((n, 6))
    den[:, :5] += inner
    den[:, 1:] += inner * tau[:, None]
    return num, den


def P(i: int, p: EHAParams = NOMINAL) -> control.TransferFunction:
    """The article's printed plant P_i for one parameter set.

    Parameters
    ----------
    i : int
        Plant index 1-4 (the quadrant it was printed for).
    p : EHAParams
        Parameter set (SI); ``K_i`` [m3/(s Pa)] is taken from it.

    Returns
    -------
    control.TransferFunction
        X_p(s)/U(s) [m/V].
    """
    import control

    if i not in (1, 2, 3, 4):
        raise ValueError(f"plant index must be 1-4, got {i!r}")
    num, den = printed_coefficients({k: getattr(p, k) for k in PLANT_PARAMETERS}, [i], p)
    return control.tf(np.trim_zeros(num[0], "f"), np.trim_zeros(den[0], "f"))


def P1(p: EHAParams = NOMINAL) -> control.TransferFunction:
    """Quadrant I, ratio makeup, Eqs 14-15.

    Parameters
    ----------
    p : EHAParams
        Parameter set (SI).

    Returns
    -------
    control.TransferFunction
        X_p(s)/U(s) [m/V].
    """
    return P(1, p)


def P2(p: EHAParams = NOMINAL) -> control.TransferFunction:
    """Quadrant II, ratio makeup, Eqs 16-17.

    Parameters
    ----------
    p : EHAParams
        Parameter set (SI).

    Returns
    -------
    control.TransferFunction
        X_p(s)/U(s) [m/V].
    """
    return P(2, p)


def P3(p: EHAParams = NOMINAL) -> control.TransferFunction:
    """Quadrant III (cap side joined), Eqs 19-20.

    Parameters
    ----------
    p : EHAParams
        Parameter set (SI).

    Returns
    -------
    control.TransferFunction
        X_p(s)/U(s) [m/V].
    """
    return P(3, p)


def P4(p: EHAParams = NOMINAL) -> control.TransferFunction:
    """Quadrant IV (rod side joined), Eqs 22-23.

    Parameters
    ----------
    p : EHAParams
        Parameter set (SI).

    Returns
    -------
    control.TransferFunction
        X_p(s)/U(s) [m/V].
    """
    return P(4, p)


def quadrant_mode(quadrant: int) -> tuple[int, bool]:
    """The plant mode of an article quadrant.

    Parameters
    ----------
    quadrant : int
        Article quadrant 1-4.

    Returns
    -------
    side : int
        ``model.plant.SIDE_A`` or ``SIDE_B``, the V2 side joined to the auxiliary circuit.
    extending : bool
        Whether the piston extends (v_p > 0).
    """
    return {1: (SIDE_B, True), 2: (SIDE_A, True), 3: (SIDE_A, False), 4: (SIDE_B, False)}[quadrant]


def linearize(p: EHAParams = NOMINAL, quadrant: int = 1, x_op=None) -> control.StateSpace:
    """Jacobian linearization of the nonlinear plant in the mode of ``quadrant``.

    Parameters
    ----------
    p : EHAParams
        Parameter set (SI); the makeup law and K_i [m3/(s Pa)] come from it.
    quadrant : int
        Article quadrant 1-4, which fixes the V2 side and the motion direction.
    x_op : array_like of 5 floats, optional
        Operating point (x_p [m], v_p [m/s], p_a [Pa], p_b [Pa], omega_m [rad/s]);
        defaults to the static equilibrium at p.x_p0. Within a mode the dynamics are
        affine, so the result does not depend on it.

    Returns
    -------
    control.StateSpace
        States (x_p, v_p, p_a, p_b, omega_m), input u [V], output x_p [m].
    """
    import control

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
    """Index of the printed plant that ``linearize(p, quadrant)`` must reproduce.

    Parameters
    ----------
    p : EHAParams
        Parameter set; its makeup law decides.
    quadrant : int
        Article quadrant 1-4.

    Returns
    -------
    int
        Plant index 1-4 (``QUADRANT_PLANTS``).
    """
    return QUADRANT_PLANTS[p.makeup][quadrant - 1]
