"""Discretization and difference equations of the two-degree-of-freedom controller.

Standard library only: the controller FMUs discretize at initialization (their
sample time ``Ts`` is a parameter) and step these difference equations. The
Tustin map here is checked against python-control's ``c2d(..., 'tustin')`` in the
tests; ``c2d`` (python-control, any method) serves analysis.

Polynomials are coefficient lists, highest power first. Discrete transfer
functions are in powers of z with ``den[0] == 1`` after normalization.
"""
from __future__ import annotations

import math
import sys
from itertools import chain
from math import comb, hypot

__all__ = ["DifferenceEquation", "TwoDofController", "split_integrators", "split_integrators_z",
           "tustin"]


def _binomial_poly(n: int, sign: float) -> list[float]:
    """Coefficients of (z + sign)^n, highest power first."""
    return [comb(n, i) * sign**i for i in range(n + 1)]


def tustin(num, den, Ts: float) -> tuple[list[float], list[float]]:
    """Tustin (bilinear) map s = (2/Ts)(z-1)/(z+1) of a proper continuous TF.

    Parameters
    ----------
    num, den : sequence of float
        Numerator and denominator polynomials in s, highest power first.
    Ts : float
        Sample time [s], > 0.

    Returns
    -------
    num_z, den_z : list of float
        Polynomials in z, both of length ``len(den)``, normalized so that
        ``den_z[0] == 1``.

    Raises
    ------
    ValueError
        For an improper transfer function, a bad ``Ts`` or a pole at s = 2/Ts.
    """
    num = [float(c) for c in num]
    den = [float(c) for c in den]
    while len(num) > 1 and num[0] == 0.0:
        num = num[1:]
    n = len(den) - 1
    if len(num) - 1 > n:
        raise ValueError("tustin: transfer function must be proper")
    if not (Ts > 0.0 and math.isfinite(Ts)):
        raise ValueError(f"tustin: sample time Ts must be > 0, got {Ts!r}")
    c = 2.0 / Ts

    def map_poly(p):
        deg = len(p) - 1
        out = [0.0] * (n + 1)
        for idx, coef in enumerate(p):
            i = deg - idx  # power of s
            if coef == 0.0:
                continue
            term = _poly_mul(_binomial_poly(i, -1.0), _binomial_poly(n - i, 1.0))
            scale = coef * c**i
            for j, t in enumerate(term):
                out[j] += scale * t
        return out

    nz, dz = map_poly(num), map_poly(den)
    a0 = dz[0]
    if a0 == 0.0:
        raise ValueError("tustin: singular mapping (pole at s = 2/Ts)")
    return [b / a0 for b in nz], [a / a0 for a in dz]


def _poly_mul(a, b):
    out = [0.0] * (len(a) + len(b) - 1)
    for i, ai in enumerate(a):
        for j, bj in enumerate(b):
            out[i + j] += ai * bj
    return out


class DifferenceEquation:
    """y = (b0 + b1 z^-1 + ...)/(1 + a1 z^-1 + ...) x in transposed direct form II.

    ``step(x, y_used)`` returns the output; ``y_used`` (default: the output) is fed to
    the recursive part, so feeding the saturated output gives anti-windup: while
    saturated the state is a finite-memory filter of bounded signals and cannot wind
    up, and without saturation it is the exact transfer function.

    Parameters
    ----------
    num_z, den_z : sequence of float
        Numerator and denominator, polynomials in z, highest power first (``num_z``
        padded with leading zeros to the length of ``den_z``); normalized by ``den_z[0]``.
    """

    __slots__ = ("b", "a", "z")

    def __init__(self, num_z, den_z):
        """Build from polynomials in z (parameters in the class docstring)."""
        n = len(den_z) - 1
        if len(num_z) != n + 1:
            num_z = [0.0] * (n + 1 - len(num_z)) + list(num_z)
        a0 = float(den_z[0])
        self.b = [float(v) / a0 for v in num_z]
        self.a = [float(v) / a0 for v in den_z]
        self.z = [0.0] * n

    def output(self, x: float) -> float:
        """Output for input x at this sample, without advancing the state.

        Parameters
        ----------
        x : float
            Input at this sample (the filter's input unit).

        Returns
        -------
        float
            Output (the filter's output unit).
        """
        return self.b[0] * x + (self.z[0] if self.z else 0.0)

    def update(self, x: float, y: float) -> None:
        """Advance the state with input x and the output y actually used.

        Parameters
        ----------
        x, y : float
            Input of this sample and the output fed back (for anti-windup, the
            saturated one).
        """
        b, a, z = self.b, self.a, self.z
        n = len(z)
        for i in range(n - 1):
            z[i] = b[i + 1] * x - a[i + 1] * y + z[i + 1]
        if n:
            z[n - 1] = b[n] * x - a[n] * y

    def step(self, x: float, y_used: float | None = None) -> float:
        """Output for x, then advance the state.

        Parameters
        ----------
        x : float
            Input at this sample.
        y_used : float, optional
            Output fed to the recursive part; default the output itself.

        Returns
        -------
        float
            The output before advancing.
        """
        y = self.output(x)
        self.update(x, y if y_used is None else y_used)
        return y

    def dc_gain(self) -> float:
        """Gain at z = 1, sum(b) / sum(a), with correctly rounded sums.

        Returns
        -------
        float
            The DC gain; inf when sum(a) is 0 (a pole at z = 1). Slow poles make
            sum(a) a small difference of O(1) coefficients, hence ``math.fsum``.
        """
        den = math.fsum(self.a)
        return math.inf if den == 0.0 else math.fsum(self.b) / den

    def reset_to(self, x: float, y: float) -> None:
        """Set the state to the steady state with constant input x and output y.

        Parameters
        ----------
        x, y : float
            Constant input and output (units of the filter's input and output).
        """
        n = len(self.z)
        # In steady state z[i] = sum_{j>i} (b[j] x - a[j] y).
        for i in range(n):
            self.z[i] = math.fsum([t for j in range(i + 1, n + 1)
                                   for t in (self.b[j] * x, -self.a[j] * y)]) + 0.0


def split_integrators(num, den, tol: float = 1e-12) -> tuple[list[float], list[float], int]:
    """Factor G = G0 / s^n out of a continuous transfer function.

    Removes trailing (relatively) zero coefficients of ``den``; use
    ``split_integrators_z`` for discrete polynomials.

    Parameters
    ----------
    num, den : sequence of float
        Polynomials in s, highest power first.
    tol : float
        Relative size below which a trailing coefficient counts as 0.

    Returns
    -------
    num, den0 : list of float
        G0's numerator (unchanged) and denominator.
    n : int
        Number of integrators 1/s.
    """
    den = [float(c) for c in den]
    n = 0
    while len(den) > 1 and abs(den[-1]) <= tol * max(abs(c) for c in den):
        den = den[:-1]
        n += 1
    return [float(c) for c in num], den, n


def split_integrators_z(num, den, tol: float = 1e-9) -> tuple[list[float], list[float], int]:
    """Factor the roots at z = 1 out of a discrete denominator.

    Parameters
    ----------
    num, den : sequence of float
        Polynomials in z, highest power first.
    tol : float
        Relative size of den(1) below which z = 1 counts as a root.

    Returns
    -------
    num, den0 : list of float
        Numerator (unchanged) and the denominator divided by (z - 1)^n.
    n : int
        Number of roots at z = 1.
    """
    den = [float(c) for c in den]
    n = 0
    while len(den) > 1 and abs(sum(den)) <= tol * sum(abs(c) for c in den):
        # Synthetic division by (z - 1).
        q = [den[0]]
        for c in den[1:-1]:
            q.append(c + q[-1])
        den = q
        n += 1
    return [float(c) for c in num], den, n


def _degree(p) -> int:
    """Degree of a polynomial (leading zeros ignored)."""
    i = 0
    while i < len(p) - 1 and p[i] == 0.0:
        i += 1
    return len(p) - 1 - i


def _direct_term(G) -> tuple[float, tuple[list[float], list[float]]]:
    """(d, (num_sp, den)) with G = d + num_sp/den and num_sp/den strictly proper."""
    num = [float(c) for c in G[0]]
    den = [float(c) for c in G[1]]
    while len(den) > 1 and den[0] == 0.0:
        den = den[1:]
    while len(num) > 1 and num[0] == 0.0:
        num = num[1:]
    if len(num) < len(den):
        return 0.0, (num, den)
    if len(num) > len(den):
        raise ValueError("controller G must be proper")
    d = num[0] / den[0]
    rest = [a - d * b for a, b in zip(num, den)][1:] or [0.0]
    return d, (rest, den)


def _norm_of(lists):
    """``norm(r, y)``: ``math.hypot`` of r, y and every float in ``lists`` (each kept
    by reference), unpacked without an iterator for up to four lists."""
    if len(lists) == 2:
        a, b = lists
        return lambda r, y: hypot(r, y, *a, *b)
    if len(lists) == 3:
        a, b, c = lists
        return lambda r, y: hypot(r, y, *a, *b, *c)
    if len(lists) == 4:
        a, b, c, d = lists
        return lambda r, y: hypot(r, y, *a, *b, *c, *d)
    return lambda r, y: hypot(r, y, *chain.from_iterable(lists))


class TwoDofController:
    """u = sat(G (F r - y)) updated at t = n Ts, held in between.

    G and F are given as continuous (num, den) in s (Tustin-mapped at ``Ts``) or as
    discrete (num_z, den_z) at ``Ts``. Inputs are sampled at the start of each
    sample interval, so the loop with the plant stepped after the controller is the
    zero-delay sampled-data loop.

    Anti-windup: G is realized as G0 followed by its integrators (poles at s = 0,
    Tustin-mapped, or at z = 1 with z/(z-1) when given discrete). While the output
    saturates, the last integrator is clamped at the limit and earlier ones stop
    integrating in the saturating direction, so the output leaves saturation as soon
    as the error reverses. Without saturation the cascade is exactly G.

    Parameters
    ----------
    G, F : tuple (num, den)
        Controller and prefilter, polynomials in s (highest power first), or in z when
        ``discrete``.
    Ts : float
        Sample time [s], > 0.
    u_max : float
        Saturation of u [unit of u, V for the EHA], > 0.
    discrete : bool
        G and F are given in z at ``Ts``.
    """

    def __init__(self, G, F, Ts: float, u_max: float = math.inf, discrete: bool = False):
        """Discretize G and F (parameters in the class docstring)."""
        if not (Ts > 0.0 and math.isfinite(Ts)):
            raise ValueError(f"parameter Ts must be > 0, got {Ts!r}")
        if not u_max > 0.0:
            raise ValueError(f"parameter u_max must be > 0, got {u_max!r}")
        self.Ts = float(Ts)
        self.u_max = float(u_max)
        if discrete:
            self._F = DifferenceEquation(*F)
            self._d, G_sp = _direct_term(G)
            num0, den0, n_int = split_integrators_z(*G_sp)
            # G0 = N / (z^n D0) stays proper; the integrators are z/(z-1).
            den0 = den0 + [0.0] * n_int
            self._G0 = DifferenceEquation(num0, den0)
            integ = ([1.0, 0.0], [1.0, -1.0])
        else:
            self._F = DifferenceEquation(*tustin(F[0], F[1], Ts))
            num0, den0, n_int = split_integrators(*G)
            if n_int and _degree(num0) > _degree(den0):
                # A biproper G with integrators (a PI, say): its direct term d goes
                # around the chain, and the strictly proper rest is split.
                self._d, G_sp = _direct_term(G)
                num0, den0, n_int = split_integrators(*G_sp)
            else:
                self._d = 0.0
            if _degree(num0) > _degree(den0):
                raise ValueError("controller G: improper after removing its integrators")
            self._G0 = DifferenceEquation(*tustin(num0, den0, Ts))
            integ = ([0.5 * Ts, 0.5 * Ts], [1.0, -1.0])
        self._I = [DifferenceEquation(*integ) for _ in range(n_int)]
        self.n_next = 0  # index of the next sample instant n Ts
        self.u = 0.0
        self.r_f = 0.0
        self.e = 0.0
        # The filter state lists, updated in place and never replaced.
        self._lists = [self._G0.z, *[i.z for i in self._I], self._F.z]
        self._safe = self._overflow_free_bound()
        self._norm = _norm_of(self._lists)

    def sample(self, r: float, y: float) -> float:
        """One controller update.

        Parameters
        ----------
        r, y : float
            Reference and measurement [unit of r and y, m for the EHA].

        Returns
        -------
        float
            The saturated control signal u [unit of u, V for the EHA].
        """
        r_f = self._F.step(r)
        e = r_f - y
        w = self._G0.step(e)
        if not self._I:
            v = w + self._d * e
            u = min(max(v, -self.u_max), self.u_max)
        else:
            # Outputs of the integrator chain with the states not yet advanced.
            ins, x = [], w
            for integ in self._I:
                ins.append(x)
                x = integ.output(x)
            direct = self._d * e
            v = x + direct
            u = min(max(v, -self.u_max), self.u_max)
            saturated = u != v
            last = len(self._I) - 1
            for i, integ in enumerate(self._I):
                xin = ins[i]
                if saturated and i < last and xin * v > 0.0:
                    # Conditional integration: hold this state (its input pushes
                    # further into saturation).
                    integ.update(0.0, integ.output(0.0))
                elif saturated and i == last:
                    integ.update(xin, u - direct)
                else:
                    integ.step(xin)
        self.r_f, self.e, self.u = r_f, e, u
        return u

    def advance(self, t: float, h: float, r: float, y: float) -> int:
        """Run every sample instant n Ts in [t, t + h) with r and y held.

        Both ends are taken ``tol`` early: 1e-6 Ts, or 64 ulps of t + h where those are
        more, so that the rounding of t and of n Ts (an ulp of 1e5 s is 1.5e-11 s)
        never takes a sample twice or drops one at large times, and neither does the
        drift of a host that sums its steps (t += h: under 1e-9 s after 1e5 steps of
        1 ms, where 1e-6 Ts is 1e-9 s).

        Parameters
        ----------
        t, h : float
            Start of the communication interval and its length [s].
        r, y : float
            Reference and measurement held over it [m for the EHA].

        Returns
        -------
        int
            How many samples ran.
        """
        count = 0
        Ts, n = self.Ts, self.n_next
        end = t + h
        tol = max(1e-6 * Ts, 64.0 * sys.float_info.epsilon * abs(end))
        first, stop = t - tol, end - tol
        while n * Ts < stop:
            if n * Ts >= first:
                self.sample(r, y)
                count += 1
            n += 1
        self.n_next = n
        return count

    def preset(self, r: float, u: float) -> None:
        """Preset the states to the steady state with r = y = ``r`` held and output ``u``.

        F is set to its steady state for the constant input r (output r_f = F(1) r,
        = r when F(1) = 1 up to rounding), so e = r_f - y with y = r (0 up to
        rounding for F(1) = 1). With integrators
        in G, G0 is at rest (e = 0), every integrator but the last holds 0 and the
        last one holds u minus the direct term: the output is u and nothing moves.
        Without integrators the steady output is G(0) e, so ``u`` must be that value
        (0 for F(0) = 1; to 1e-9 max(1, |u|, u_max), the rounding of F(1) = 1) and the
        output is G(0) e; G0 is set to its steady state for that e. The sample
        counter is left alone and the outputs (u, r_f, e) take the steady values.

        Parameters
        ----------
        r : float
            Reference and measurement held [unit of r and y, m for the EHA].
        u : float
            Output to hold [unit of u, V for the EHA]; |u| <= u_max.

        Raises
        ------
        ValueError
            Naming the value when u is not finite, beyond u_max, when F has an
            infinite DC gain, or when a G without integrators cannot hold u.
        """
        r, u = float(r), float(u)
        if not (math.isfinite(r) and math.isfinite(u)):
            raise ValueError(f"preset: r_init = {r!r} and u_init = {u!r} must be finite")
        if abs(u) > self.u_max:
            raise ValueError(f"preset: u_init = {u!r} is beyond the saturation u_max = "
                             f"{self.u_max!r}")
        F_dc = self._F.dc_gain()
        if not math.isfinite(F_dc):
            raise ValueError("preset: the prefilter F has no finite DC gain")
        # F(1) = 1 (unit DC gain) holds for the coefficients only up to their rounding
        # (1e-9 for the slow prefilters at Ts = 1 ms); its steady state for r_f = r
        # then gives e = O(1e-15) instead of the O(1e-10) of r_f = F(1) r.
        unit = abs(F_dc - 1.0) <= 1e-6
        if self._I and not unit and r != 0.0:
            raise ValueError(f"preset: r = y = {r!r} is no steady state: G integrates "
                             f"e = F(1) r - y and the prefilter's F(1) = {F_dc!r} is not 1")
        self._F.reset_to(r, r if unit else F_dc * r)
        r_f = self._F.output(r)
        e = r_f - r
        G0_dc = self._G0.dc_gain()
        if not math.isfinite(G0_dc):
            raise ValueError("preset: G has no finite DC gain after removing its integrators")
        w = G0_dc * e
        self._G0.reset_to(e, w)
        self.r_f, self.e, self.u = r_f, e, self._preset_G(r, u, e)

    def _preset_G(self, r: float, u: float, e: float) -> float:
        """Preset the integrators of G (G0 already holds its steady state for ``e``) so
        that the output is ``u``; the steady output."""
        if self._I:
            # e is 0 up to the rounding of F's coefficients (F(1) = 1 + O(1e-12)):
            # G0 holds its steady state for that e, the integrators before the last
            # hold 0, and the last one is set so the output is exactly u.
            x = self._G0.output(e)
            for integ in self._I[:-1]:
                integ.reset_to(0.0, 0.0)
                x = integ.output(x)
            last = self._I[-1]
            last.reset_to(0.0, 0.0)
            if last.z:
                last.z[0] = (u - self._d * e) - last.b[0] * x
            return u
        v = self._G0.output(e) + self._d * e
        u_ss = min(max(v, -self.u_max), self.u_max)
        if abs(u_ss - u) > 1e-9 * max(1.0, abs(u), self.u_max):
            raise ValueError(
                f"preset: u_init = {u!r} cannot be held at r = y = {r!r}: G has no "
                f"integrator, so its steady output there is G(0) e = {u_ss!r}")
        return u_ss

    def snapshot(self) -> tuple:
        """A cheap copy of the whole state, for ``restore`` (not plain JSON).

        Returns
        -------
        tuple
            Copies of the filter state lists, the sample counter and u, r_f, e.
        """
        return ([z[:] for z in self._lists], self.n_next, self.u, self.r_f, self.e)

    def restore(self, snap: tuple) -> None:
        """Return to a state taken by ``snapshot``.

        Parameters
        ----------
        snap : tuple
            What ``snapshot`` returned on this controller.
        """
        lists, self.n_next, self.u, self.r_f, self.e = snap
        for z, saved in zip(self._lists, lists):
            z[:] = saved

    def _overflow_free_bound(self) -> float:
        """B such that up to two samples cannot overflow from |r|, |y|, |states| <= B.

        With K the largest coefficient magnitude of all filters, D = max(K, |d|, 1) + 2
        bounds what one operation does to a bound W on its operands, rounding included:
        a filter's output b0 x + z0 and new states b x - a y + z stay within D**2 W, and
        so do the combinations e = r_f - y, v = x + d e, u - d e (saturation only
        shrinks). One sample runs the prefilter, G0 and the integrators (``stages``)
        and those three combinations in a chain, so its values stay within
        D**(2 (stages + 3)) W; two samples within the square of that. A window of one
        communication step h <= Ts holds at most two sample instants.

        Returns
        -------
        float
            The bound (0 when the coefficients are too large for any to exist).
        """
        coefs = [abs(v) for f in (self._F, self._G0, *self._I) for v in (*f.b, *f.a)]
        D = max([1.0, abs(self._d), *coefs]) + 2.0
        exponent = 2 * 2 * (2 + len(self._I) + 3)
        try:
            return 1e300 / D ** exponent
        except OverflowError:
            return 0.0

    def advance_guarded(self, t: float, h: float, r: float, y: float) -> bool:
        """``advance``, unless the state would become non-finite: then it is kept.

        ``snapshot``, ``advance``, ``state_finite`` and ``restore`` on failure (the
        controller FMU's overflow guard). When h <= Ts and the inputs and states are
        all within ``_overflow_free_bound`` (one ``math.hypot`` over them), the step
        cannot overflow and runs without the snapshot: the same arithmetic, so the same
        result bit for bit.

        Parameters
        ----------
        t, h : float
            Start of the communication interval and its length [s].
        r, y : float
            Reference and measurement held over it [m for the EHA].

        Returns
        -------
        bool
            True when the step was taken, False when it was undone.
        """
        if h <= self.Ts and self._norm(r, y) <= self._safe:
            self.advance(t, h, r, y)
            return True
        snap = self.snapshot()
        self.advance(t, h, r, y)
        if self.state_finite():
            return True
        self.restore(snap)
        return False

    def state_finite(self) -> bool:
        """True when every float of the state (filter states, u, r_f, e) is finite.

        Returns
        -------
        bool
            The same floats ``get_state`` holds, checked without building it.
        """
        isfinite = math.isfinite
        lists = self._lists
        # A finite sum means every term is finite (inf/nan propagate); a sum that
        # overflowed is decided by the loop below.
        if isfinite(sum(map(sum, lists), self.u + self.r_f + self.e)):
            return True
        for z in lists:
            for v in z:
                if not isfinite(v):
                    return False
        return isfinite(self.u) and isfinite(self.r_f) and isfinite(self.e)

    def get_state(self) -> dict:
        """The whole state in plain JSON types.

        Returns
        -------
        dict
            Filter states "G0", "I" (one list per integrator), "F", the sample
            counter "n_next" and the outputs "u" [V], "r_f", "e" [m].
        """
        return {
            "G0": list(self._G0.z),
            "I": [list(i.z) for i in self._I],
            "F": list(self._F.z),
            "n_next": self.n_next,
            "u": self.u,
            "r_f": self.r_f,
            "e": self.e,
        }

    def set_state(self, s: dict) -> None:
        """Restore a state from ``get_state`` of a controller with the same G, F, Ts.

        Parameters
        ----------
        s : dict
            As ``get_state`` returns it.
        """
        self._G0.z[:] = [float(v) for v in s["G0"]]
        for integ, z in zip(self._I, s["I"]):
            integ.z[:] = [float(v) for v in z]
        self._F.z[:] = [float(v) for v in s["F"]]
        self.n_next = int(s["n_next"])
        self.u, self.r_f, self.e = float(s["u"]), float(s["r_f"]), float(s["e"])
