"""Checks evaluated on a finished run: the tracking envelope and plain bounds.

The envelope of a reference r(t) is the pointwise min/max of the responses of two
transfer functions T_L and T_U to r. The responses are computed exactly for the
sampled reference the loop sees (r held over each communication step: zero-order
hold), with scipy's ZOH discretization in second-order sections.

The bounds come from the scenario (``lower``/``upper`` in one of the forms of
``model.tf_forms``, built with ``LTI.from_spec``) or from a named preset in
``cosim.presets``; this module has no default.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["LTI", "envelope", "check_envelope", "check_bounds"]


@dataclass(frozen=True)
class LTI:
    """A continuous SISO transfer function as zeros, poles [rad/s] and gain (zpk)."""

    zeros: tuple
    poles: tuple
    k: float

    @classmethod
    def from_spec(cls, spec) -> LTI:
        """The transfer function of a parsed file table.

        Parameters
        ----------
        spec : model.tf_forms.NumDen, Zpk or Corner
            A validated transfer-function table.

        Returns
        -------
        LTI
            Its zeros, poles [rad/s] and gain.
        """
        from model.tf_forms import NumDen

        if isinstance(spec, NumDen):
            return cls.from_tf(*spec.num_den())
        return cls(*spec.zpk())

    @classmethod
    def from_corners(cls, gain=1.0, zeros=(), poles=(), n_int=0) -> LTI:
        """K prod(s/z+1) / (s^n_int prod(s/p+1)).

        Parameters
        ----------
        gain : float
            K.
        zeros, poles : sequence of float
            Corner frequencies > 0 [rad/s].
        n_int : int
            Number of integrators.

        Returns
        -------
        LTI
            The transfer function.
        """
        from model.tf_forms import Corner

        return cls(*Corner(form="corner", gain=gain, zeros=list(zeros), poles=list(poles), n_int=n_int).zpk())

    @classmethod
    def from_tf(cls, num, den) -> LTI:
        """num(s)/den(s).

        Parameters
        ----------
        num, den : sequence of float
            Polynomial coefficients in s, highest power first.

        Returns
        -------
        LTI
            The transfer function.
        """
        from scipy import signal

        z, p, k = signal.tf2zpk(np.asarray(num, float), np.asarray(den, float))
        return cls(tuple(z), tuple(p), float(k))

    def state_space(self):
        """A well-conditioned real realization (A, B, C, D): a series of first- and
        second-order sections, each monic num/den in controllable form, gain last.
        (The companion form of the whole polynomial loses ~1e-4 of a unit step for
        the Eq 25 lower bound: its poles cluster near each other.)"""
        pz = _groups(self.poles)
        zz = _groups(self.zeros)
        if len(self.zeros) > len(self.poles):
            raise ValueError("transfer function must be proper")
        zz.sort(key=len, reverse=True)
        pz.sort(key=len, reverse=True)
        sections = []
        for i, den in enumerate(pz):
            num = zz[i] if i < len(zz) else np.array([1.0])
            sections.append(_section(num, den))
        for num in zz[len(pz):]:  # only when there are no poles (static gain)
            sections.append((np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[num[-1]]])))
        if not sections:
            sections.append((np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.ones((1, 1))))
        A, B, C, D = sections[0]
        for A2, B2, C2, D2 in sections[1:]:
            n1, n2 = A.shape[0], A2.shape[0]
            A = np.block([[A, np.zeros((n1, n2))], [B2 @ C, A2]])
            B = np.vstack([B, B2 @ D])
            C = np.hstack([D2 @ C, C2])
            D = D2 @ D
        return A, B, self.k * C, self.k * D

    def response(self, u: np.ndarray, dt: float) -> np.ndarray:
        """Response at t_n = n dt to u held constant over [t_n, t_n+1), from rest
        (exact ZOH discretization; shape of u).

        y[n] = D u[n] + sum_k g[k] u[n-1-k] with the Markov parameters
        g[k] = C_d A_d^k B_d, computed by doubling and applied by FFT convolution:
        the same numbers as stepping the discrete state space, without a Python loop.
        """
        from scipy import signal

        u = np.asarray(u, float)
        N = len(u)
        A, B, C, D = self.state_space()
        if A.shape[0] == 0 or N < 2:
            return float(D[0, 0]) * u if A.shape[0] == 0 else np.full(N, float(D[0, 0]) * u[0] if N else 0.0)
        Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, C, D), dt, method="zoh")
        P, Apow = Bd, Ad
        while P.shape[1] < N - 1:
            P = np.hstack([P, Apow @ P])
            Apow = Apow @ Apow
        g = (Cd @ P[:, :N - 1]).ravel()
        y = float(Dd[0, 0]) * u
        y[1:] += signal.fftconvolve(u, g)[:N - 1]
        return y


def _groups(roots) -> list[np.ndarray]:
    """Real monic polynomials (highest power first) of degree 1 or 2 whose roots
    are ``roots``: complex pairs, then real roots two by two."""
    r = np.asarray(roots, complex)
    tol = 1e-9 * np.maximum(1.0, np.abs(r))
    real = sorted(r[np.abs(r.imag) <= tol].real)
    cplx = sorted((c for c in r[r.imag > tol]), key=lambda c: (c.real, c.imag))
    out = [np.array([1.0, -2.0 * c.real, abs(c) ** 2]) for c in cplx]
    for i in range(0, len(real) - 1, 2):
        out.append(np.array([1.0, -(real[i] + real[i + 1]), real[i] * real[i + 1]]))
    if len(real) % 2:
        out.append(np.array([1.0, -real[-1]]))
    return out


def _section(num: np.ndarray, den: np.ndarray):
    """Controllable-form realization of num/den (den monic, deg num <= deg den <= 2)."""
    n = len(den) - 1
    num = np.concatenate([np.zeros(n + 1 - len(num)), num])
    b0 = num[0]
    a = den[1:]
    c = num[1:] - b0 * a
    A = np.zeros((n, n))
    A[0, :] = -a
    if n == 2:
        A[1, 0] = 1.0
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    return A, B, c.reshape(1, n), np.array([[b0]])


def envelope(r: np.ndarray, dt: float, lower: LTI, upper: LTI) -> tuple[np.ndarray, np.ndarray]:
    """Pointwise (min, max) of the responses of ``lower`` and ``upper`` to r (shape (n,))."""
    y_l = lower.response(r, dt)
    y_u = upper.response(r, dt)
    return np.minimum(y_l, y_u), np.maximum(y_l, y_u)


def check_envelope(t, x, r, dt, lower: LTI, upper: LTI, tolerance: float) -> dict:
    """Envelope check of x (shape (n,)) against reference r on the uniform grid t.

    Returns passed, the max violation beyond the envelope (0 inside; tolerance not
    subtracted) with its time, the errors against the reference (x - r, where the
    final error uses the reference held over the last step) and the bounds' arrays
    under the private key ``_bounds`` for plotting.
    """
    lo, hi = envelope(r, dt, lower, upper)
    viol = np.maximum(np.maximum(lo - x, x - hi), 0.0)
    i = int(np.argmax(viol)) if len(viol) else 0
    err = x - r
    r_last = r[-2] if len(r) > 1 else r[-1]
    max_v = float(viol[i]) if len(viol) else 0.0
    return {
        "passed": bool(max_v <= tolerance),
        "max_violation": max_v,
        "time_of_max_violation": float(t[i]) if len(t) else None,
        "max_abs_error": float(np.max(np.abs(err))) if len(err) else None,
        "final_error": float(x[-1] - r_last) if len(x) else None,
        "final_lower": float(lo[-1]) if len(lo) else None,
        "final_upper": float(hi[-1]) if len(hi) else None,
        "_bounds": (lo, hi),
    }


def check_bounds(t, x, vmin: float | None, vmax: float | None, t_start: float, tolerance: float) -> dict:
    """x within [vmin, vmax] (either may be None) for t >= t_start."""
    mask = t >= t_start
    xs = x[mask]
    viol = np.zeros_like(xs)
    if vmin is not None:
        viol = np.maximum(viol, vmin - xs)
    if vmax is not None:
        viol = np.maximum(viol, xs - vmax)
    i = int(np.argmax(viol)) if len(viol) else 0
    max_v = float(viol[i]) if len(viol) else 0.0
    return {
        "passed": bool(max_v <= tolerance),
        "max_violation": max_v,
        "time_of_max_violation": float(t[mask][i]) if len(viol) else None,
    }
