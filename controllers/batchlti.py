"""Batched SISO LTI helpers: many transfer functions at once, one per row.

python-control handles one system at a time; verifying ~100k plants needs the same
operations on stacks. A batch of transfer functions is a pair of coefficient arrays
``num`` (n, dn+1) and ``den`` (n, dd+1), highest power first, one system per row;
leading zero columns are allowed (rows of lower degree).

Checked against python-control (``roots``, ``c2d(..., 'zoh')``, ``step_response``)
in ``tests/test_qft_batchlti.py``.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg

__all__ = ["controllable_ss", "modal_freqresp", "polyadd_rows", "polymul_rows", "polyval_rows",
           "residues_rows", "roots_rows", "step_rows", "zoh_modal"]


def polyval_rows(coef: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Row-wise Horner evaluation of many polynomials.

    Parameters
    ----------
    coef : ndarray, shape (n, d+1)
        Coefficients, one polynomial per row, highest power first.
    s : ndarray of complex, shape (m,), (1, m) or (n, m)
        Points (e.g. j w [rad/s]).

    Returns
    -------
    ndarray of complex, shape (n, m)
        Values of each row's polynomial at its points.
    """
    s = np.atleast_2d(s)
    out = np.broadcast_to(coef[:, :1], (coef.shape[0], s.shape[-1])).astype(complex)
    for i in range(1, coef.shape[1]):
        out *= s
        out += coef[:, i:i + 1]
    return out


def polymul_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise polynomial product.

    Parameters
    ----------
    a : ndarray, shape (n, da+1)
        Polynomials, highest power first.
    b : ndarray, shape (n, db+1) or (db+1,)
        Polynomials, or one polynomial for all rows.

    Returns
    -------
    ndarray, shape (n, da+db+1)
        The products.
    """
    a = np.atleast_2d(a)
    b = np.atleast_2d(b)
    n = max(a.shape[0], b.shape[0])
    out = np.zeros((n, a.shape[1] + b.shape[1] - 1))
    for j in range(b.shape[1]):
        out[:, j:j + a.shape[1]] += a * b[:, j:j + 1]
    return out


def polyadd_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise sum of polynomials of different lengths (aligned at the constant term).

    Parameters
    ----------
    a, b : ndarray, shape (n, .) or (.,)
        Polynomials, highest power first (a 1-D one is added to every row).

    Returns
    -------
    ndarray
        The sums, as wide as the wider input.
    """
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    width = max(a.shape[1], b.shape[1])
    out = np.zeros((max(a.shape[0], b.shape[0]), width))
    out[:, width - a.shape[1]:] += a
    out[:, width - b.shape[1]:] += b
    return out


def _degree_groups(coef: np.ndarray):
    """Yield (row indices, coefficients with the common leading zero columns removed)."""
    nz = coef != 0.0
    lead = np.where(nz.any(axis=1), nz.argmax(axis=1), coef.shape[1] - 1)
    for k in np.unique(lead):
        rows = np.flatnonzero(lead == k)
        yield rows, coef[rows, k:]


def roots_rows(coef: np.ndarray) -> np.ndarray:
    """Roots of every row polynomial.

    Companion-matrix eigenvalues (LAPACK balances them), batched per degree.

    Parameters
    ----------
    coef : array_like, shape (n, d+1)
        Polynomials, highest power first; leading zeros allowed.

    Returns
    -------
    ndarray of complex, shape (n, d)
        Roots (units of the variable, e.g. 1/s); rows of lower degree padded with nan.
    """
    coef = np.atleast_2d(np.asarray(coef, dtype=float))
    d = coef.shape[1] - 1
    out = np.full((coef.shape[0], d), np.nan + 0j)
    for rows, c in _degree_groups(coef):
        deg = c.shape[1] - 1
        if deg == 0:
            continue
        comp = np.zeros((rows.size, deg, deg))
        comp[:, 0, :] = -c[:, 1:] / c[:, :1]
        comp[:, np.arange(1, deg), np.arange(deg - 1)] = 1.0
        out[rows, :deg] = np.linalg.eigvals(comp)
    return out


def residues_rows(num: np.ndarray, den: np.ndarray):
    """Poles and residues of strictly proper rows num/den with simple poles.

    Parameters
    ----------
    num, den : ndarray
        Numerator and denominator rows, highest power first.

    Returns
    -------
    poles : ndarray of complex, shape (n, d)
        Poles [1/s]; padding entries (rows of lower degree) are 0.
    residues : ndarray of complex, shape (n, d)
        Residues (units of num/den times 1/s); 0 at padding, so it adds nothing to a sum.
    """
    poles = roots_rows(den)
    pad = np.isnan(poles)
    p = np.where(pad, 0.0, poles)
    d = den.shape[1] - 1
    dden = den[:, :-1] * np.arange(d, 0, -1)[None, :]
    r = polyval_rows(num, p) / polyval_rows(dden, p)
    r = np.where(pad, 0.0, r)
    return p, r


def zoh_modal(num: np.ndarray, den: np.ndarray, Ts: float):
    """Zero-order-hold equivalents of strictly proper rows, in diagonal (modal) form.

    P(s) = sum r_k/(s - p_k) maps to P_d(z) = sum r_k beta_k / (z - lambda_k) with
    lambda_k = exp(p_k Ts) and beta_k = (exp(p_k Ts) - 1)/p_k (Ts at p_k = 0): the
    exact ZOH discretization for simple poles.

    Parameters
    ----------
    num, den : ndarray
        Continuous rows, highest power first.
    Ts : float
        Sample time [s].

    Returns
    -------
    lam : ndarray of complex, shape (n, d)
        Discrete poles.
    beta : ndarray of complex, shape (n, d)
        Input weights [s].
    r : ndarray of complex, shape (n, d)
        Residues of the continuous rows.
    """
    p, r = residues_rows(num, den)
    lam = np.exp(p * Ts)
    small = np.abs(p * Ts) < 1e-12
    beta = np.where(small, Ts, np.expm1(p * Ts) / np.where(small, 1.0, p))
    pad = (r == 0.0) & (p == 0.0)
    lam = np.where(pad, 0.0, lam)
    beta = np.where(pad, 0.0, beta)
    return lam, beta, r


def modal_freqresp(lam, beta, r, z: np.ndarray) -> np.ndarray:
    """Frequency response of modal rows, sum_k r_k beta_k / (z - lambda_k).

    Parameters
    ----------
    lam, beta, r : ndarray of complex, shape (n, d)
        As returned by ``zoh_modal``.
    z : ndarray of complex, shape (m,) or (n, m)
        Points on the unit circle, exp(j w Ts).

    Returns
    -------
    ndarray of complex, shape (n, m)
        The discrete responses.
    """
    z = np.atleast_2d(z)
    out = np.zeros((lam.shape[0], z.shape[-1]), dtype=complex)
    for k in range(lam.shape[1]):
        out += (r[:, k] * beta[:, k])[:, None] / (z - lam[:, k:k + 1])
    return out


def controllable_ss(num, den):
    """Controllable canonical state-space form of one proper transfer function.

    Parameters
    ----------
    num, den : array_like
        Coefficients, highest power first.

    Returns
    -------
    A, B, C, D : ndarray
        State-space matrices (shapes (n, n), (n, 1), (1, n), (1, 1)).
    """
    num = np.trim_zeros(np.asarray(num, dtype=float), "f")
    den = np.trim_zeros(np.asarray(den, dtype=float), "f")
    num, den = num / den[0], den / den[0]
    n = den.size - 1
    num = np.concatenate([np.zeros(n + 1 - num.size), num])
    D = num[0]
    C = (num[1:] - D * den[1:])[None, :]
    A = np.zeros((n, n))
    if n:
        A[0, :] = -den[1:]
        A[np.arange(1, n), np.arange(n - 1)] = 1.0
    B = np.zeros((n, 1))
    if n:
        B[0, 0] = 1.0
    return A, B, C, np.array([[D]])


def step_rows(num: np.ndarray, den: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Unit-step responses of stable proper rows num/den at uniform times.

    Each row is simulated exactly (matrix exponential of its controllable canonical
    form, batched) after frequency scaling s = w0 sigma with w0 = abs(a_N)^(1/N), which
    keeps the companion coefficients O(1) for any pole spread.

    Parameters
    ----------
    num, den : ndarray
        Rows, highest power first.
    t : ndarray
        Uniform times [s], starting at 0.

    Returns
    -------
    ndarray, shape (n, len(t))
        Responses to a unit step (units of num/den).
    """
    num = np.atleast_2d(np.asarray(num, dtype=float))
    den = np.atleast_2d(np.asarray(den, dtype=float))
    t = np.asarray(t, dtype=float)
    dt = t[1] - t[0]
    out = np.empty((den.shape[0], t.size))
    width = den.shape[1]
    num = polyadd_rows(np.zeros((1, width)), num)
    for rows, dc in _degree_groups(den):
        nn = num[rows, width - dc.shape[1]:]
        if np.any(num[rows, :width - dc.shape[1]] != 0.0):
            raise ValueError("step_rows: improper transfer function")
        a = dc[:, 1:] / dc[:, :1]
        b = nn / dc[:, :1]
        N = a.shape[1]
        last = np.abs(a[:, -1])
        w0 = np.where(last > 0, last ** (1.0 / N), 1.0)
        pw = w0[:, None] ** np.arange(1, N + 1)[None, :]
        a_h = a / pw
        D = b[:, 0]
        c_h = (b[:, 1:] - D[:, None] * a) / pw
        k = rows.size
        M = np.zeros((k, N + 1, N + 1))
        M[:, 0, :N] = -a_h
        M[:, np.arange(1, N), np.arange(N - 1)] = 1.0
        M[:, 0, N] = 1.0
        M *= (w0 * dt)[:, None, None]
        E = scipy.linalg.expm(M)
        Phi, Gam = E[:, :N, :N], E[:, :N, N]
        x = np.zeros((k, N))
        y = np.empty((k, t.size))
        for i in range(t.size):
            y[:, i] = np.einsum("kn,kn->k", c_h, x) + D
            x = np.einsum("kij,kj->ki", Phi, x) + Gam
        out[rows] = y
    return out
