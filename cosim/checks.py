"""Checks evaluated on a finished run: the tracking envelope and plain bounds.

The envelope of a reference r(t) is the pointwise min/max of the responses of two
transfer functions T_L and T_U to r (docs/model.md, "Controllers and
specifications"), taken relative to the reference's initial value r0 (its value
just before the start time, where the loop is at rest): bound = r0 + T (r - r0),
which is T r when r0 = 0. The responses are computed exactly for the sampled
reference the loop sees (r held over each communication step: zero-order hold),
with a ZOH discretization in second-order sections (``scipy.signal.cont2discrete``)
applied by FFT convolution (``scipy.signal.fftconvolve``).

``evaluate(scenario, result)`` evaluates every check of a scenario on a run's
result. A check over a run that did not reach its stop time is ``incomplete``,
never passed. Envelope checks also report, per reference step, the overshoot, the
10-90 % rise time, the 2 % settling time and the steady-state error.

The bounds come from the scenario (``lower``/``upper`` in one of the forms of
``model.tf_forms``, built with ``LTI.from_spec``) or from a named preset in
``cosim.presets``; this module has no default.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["LTI", "envelope", "check_envelope", "step_metrics", "check_bounds", "reference_initial", "STATUSES",
           "evaluate"]


@dataclass(frozen=True)
class LTI:
    """A continuous SISO transfer function as zeros, poles [rad/s] and gain (zpk).

    Parameters
    ----------
    zeros, poles : tuple of complex
        Roots of the numerator and denominator [rad/s]; complex ones in conjugate pairs.
    k : float
        Gain: G(s) = k prod(s - z) / prod(s - p).
    """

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
        the Eq 25 lower bound: its poles cluster near each other.)

        Returns
        -------
        A, B, C, D : numpy.ndarray
            Shapes (n, n), (n, 1), (1, n), (1, 1), n the number of poles.

        Raises
        ------
        ValueError
            The transfer function is improper.
        """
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

        Parameters
        ----------
        u : numpy.ndarray
            Input samples, shape (n,).
        dt : float
            Sample interval [s], > 0.

        Returns
        -------
        numpy.ndarray
            Output samples, shape (n,), in the unit of u times the gain's unit.
        """
        # scipy.signal is imported where a response is computed, not with the module:
        # loading a scenario needs LTI but not the import's 0.85 s of CPU (a sweep's
        # workers have it from their forkserver, cosim.sweep.pool.PRELOAD)
        from scipy import signal

        u = np.asarray(u, float)
        N = len(u)
        key = (self, float(dt), N)
        hit = _MARKOV.get(key)
        if hit is None:
            A, B, C, D = self.state_space()
            if A.shape[0] == 0 or N < 2:
                return float(D[0, 0]) * u if A.shape[0] == 0 else np.full(N, float(D[0, 0]) * u[0] if N else 0.0)
            Ad, Bd, *_ = signal.cont2discrete((A, B, C, D), dt, method="zoh")
            P, Apow = Bd, Ad
            while P.shape[1] < N - 1:
                P = np.hstack([P, Apow @ P])
                Apow = Apow @ Apow
            g = (C @ P[:, :N - 1]).ravel()
            g.flags.writeable = False
            _bounded_put(_MARKOV, key, (float(D[0, 0]), g))
            hit = _MARKOV[key]
        ukey = (key, hashlib.blake2b(np.ascontiguousarray(u).view(np.uint8), digest_size=16).digest())
        y = _RESPONSES.get(ukey)
        if y is None:
            d0, g = hit
            y = d0 * u
            y[1:] += signal.fftconvolve(u, g)[:N - 1]
            y.flags.writeable = False
            _bounded_put(_RESPONSES, ukey, y)
        return y.copy()


def _bounded_put(cache: dict, key, value, size: int = 16) -> None:
    """``cache[key] = value``, the oldest entry dropped when ``cache`` holds ``size``."""
    if key not in cache and len(cache) >= size:
        cache.pop(next(iter(cache)))
    cache[key] = value


#: Markov parameters (D, g) by (LTI, dt, number of samples): the same bounds over the
#: same grid (every run of a sweep) are discretized once per process.
_MARKOV: dict[tuple, tuple[float, np.ndarray]] = {}
#: Responses by (the ``_MARKOV`` key, a digest of the input's bytes): the runs of a sweep
#: that share a reference (the same step, say) convolve it once per process (an FFT
#: convolution of 20,001 samples is some 4 ms; the digest 0.1 ms).
_RESPONSES: dict[tuple, np.ndarray] = {}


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
    """Pointwise (min, max) of the responses of ``lower`` and ``upper`` to r.

    Parameters
    ----------
    r : numpy.ndarray
        Reference samples, shape (n,), held over each interval, from rest.
    dt : float
        Sample interval [s].
    lower, upper : LTI
        The bounding transfer functions.

    Returns
    -------
    lo, hi : numpy.ndarray
        The envelope, shapes (n,), in the unit of r.
    """
    y_l = lower.response(r, dt)
    y_u = upper.response(r, dt)
    return np.minimum(y_l, y_u), np.maximum(y_l, y_u)


def check_envelope(t, x, r, dt, lower: LTI, upper: LTI, tolerance: float, r0: float = 0.0) -> dict:
    """Envelope check of x against reference r on the uniform grid t.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Communication points [s].
    x : ndarray, shape (n,)
        The checked variable at ``t`` (unit of the reference).
    r : ndarray, shape (n,)
        The reference at ``t``, held over each step.
    dt : float
        Step of the grid [s].
    lower, upper : LTI
        The bounds T_L and T_U.
    tolerance : float
        Allowed violation (unit of x).
    r0 : float
        Initial value of the reference: the bounds are r0 + T (r - r0).

    Returns
    -------
    dict
        ``passed``; ``max_violation`` beyond the envelope (0 inside; tolerance not
        subtracted) and its time; ``max_abs_error`` = max |x - r| over the run and
        its time (at a reference step it is the step height: the per-step metrics
        describe the transient); ``final_error`` = x - r at the end, with the
        reference held over the last step; the final bounds; ``steps`` (see
        ``step_metrics``); the bounds' arrays under the private key ``_bounds``.
        Non-finite samples count as violations (NaN is reported, never passed).
    """
    x = np.asarray(x, float)
    r = np.asarray(r, float)
    if r0 == 0.0:
        lo, hi = envelope(r, dt, lower, upper)
    else:
        lo, hi = envelope(r - r0, dt, lower, upper)
        lo, hi = lo + r0, hi + r0
    viol = np.maximum(np.maximum(lo - x, x - hi), 0.0)
    bad = ~np.isfinite(viol)
    n = len(viol)
    if n and bad.any():
        i = int(np.argmax(bad))
        max_v = math.nan
    else:
        i = int(np.argmax(viol)) if n else 0
        max_v = float(viol[i]) if n else 0.0
    err = np.abs(x - r)
    ie = int(np.nanargmax(err)) if n and np.isfinite(err).any() else 0
    r_last = r[-2] if len(r) > 1 else (r[-1] if len(r) else math.nan)
    return {
        "passed": bool(max_v <= tolerance),
        "max_violation": max_v,
        "time_of_max_violation": float(t[i]) if n else None,
        "max_abs_error": float(err[ie]) if n else None,
        "time_of_max_abs_error": float(t[ie]) if n else None,
        "final_error": float(x[-1] - r_last) if n else None,
        "final_lower": float(lo[-1]) if n else None,
        "final_upper": float(hi[-1]) if n else None,
        "steps": step_metrics(t, x, r, r0),
        "_bounds": (lo, hi),
    }


def step_metrics(t, x, r, r0: float = 0.0, band: float = 0.02) -> list[dict]:
    """Step-response figures for every step of a piecewise-constant reference.

    A step is a jump of r after which r stays constant for at least two samples
    (a square wave's edges; a sine or a ramp has none). The response to a step at
    index i is x over [t_i, t_e], t_e the next jump (or the end of the run).

    Parameters
    ----------
    t : ndarray, shape (n,)
        Communication points [s].
    x : ndarray, shape (n,)
        Response (unit of r).
    r : ndarray, shape (n,)
        Reference, held over each step.
    r0 : float
        The reference's value before ``t[0]``.
    band : float
        Settling band as a fraction of the step height (0.02: 2 %).

    Returns
    -------
    list of dict
        Per step: ``time`` [s], ``from``, ``to`` (unit of r); ``overshoot`` (unit of
        r, >= 0) and ``overshoot_pct`` (% of the step height); ``rise_time`` [s]
        from 10 % to 90 % of the step (None if 90 % is not reached);
        ``settling_time`` [s] after the step until x stays within ``band`` of the
        step height around the new level (None if it has not settled by t_e);
        ``steady_state_error`` = x(t_e) - to.
    """
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    r = np.asarray(r, float)
    n = len(r)
    if n < 2:
        return []
    prev = np.concatenate([[r0], r[:-1]])
    jumps = np.flatnonzero(r != prev)
    out = []
    for k, i in enumerate(jumps):
        j = int(jumps[k + 1]) if k + 1 < len(jumps) else n
        if j - i < 2 or (k > 0 and jumps[k - 1] == i - 1):
            continue  # not constant after the jump, or r was still moving before it
        a, b = float(prev[i]), float(r[i])
        d = b - a
        e = min(j, n - 1)
        seg_t = t[i:e + 1] - t[i]
        y = (x[i:e + 1] - a) / d  # normalized response: 0 before, 1 at the new level
        if not np.isfinite(y).all():
            out.append({"time": float(t[i]), "from": a, "to": b, "overshoot": None, "overshoot_pct": None,
                        "rise_time": None, "settling_time": None, "steady_state_error": None})
            continue
        over = max(0.0, float(np.max(y)) - 1.0)
        rise = None
        t10, t90 = _crossing(seg_t, y, 0.1), _crossing(seg_t, y, 0.9)
        if t10 is not None and t90 is not None:
            rise = t90 - t10
        outside = np.flatnonzero(np.abs(y - 1.0) > band)
        if len(outside) == 0:
            settle = 0.0
        elif outside[-1] == len(y) - 1:
            settle = None
        else:
            settle = float(seg_t[outside[-1] + 1])
        out.append({
            "time": float(t[i]), "from": a, "to": b,
            "overshoot": over * abs(d), "overshoot_pct": 100.0 * over,
            "rise_time": rise, "settling_time": settle,
            "steady_state_error": float(x[e] - b),
        })
    return out


def _crossing(t, y, level: float):
    """First time y reaches ``level`` (linear interpolation between samples), or None."""
    idx = np.flatnonzero(y >= level)
    if len(idx) == 0:
        return None
    k = int(idx[0])
    if k == 0:
        return float(t[0])
    y0, y1 = y[k - 1], y[k]
    return float(t[k - 1] + (t[k] - t[k - 1]) * (level - y0) / (y1 - y0))


def check_bounds(t, x, vmin: float | None, vmax: float | None, t_start: float, tolerance: float) -> dict:
    """x within [vmin, vmax] (either may be None) for t >= t_start.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Communication points [s].
    x : ndarray, shape (n,)
        The checked variable.
    vmin, vmax : float or None
        Bounds (unit of x).
    t_start : float
        Start of the checked interval [s].
    tolerance : float
        Allowed violation (unit of x).

    Returns
    -------
    dict
        ``passed``, ``max_violation`` (0 inside; NaN for a non-finite sample) and its
        time.
    """
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    mask = t >= t_start
    xs = x[mask]
    viol = np.zeros_like(xs)
    if vmin is not None:
        viol = np.maximum(viol, vmin - xs)
    if vmax is not None:
        viol = np.maximum(viol, xs - vmax)
    bad = ~np.isfinite(viol)
    if len(viol) and bad.any():
        i, max_v = int(np.argmax(bad)), math.nan
    else:
        i = int(np.argmax(viol)) if len(viol) else 0
        max_v = float(viol[i]) if len(viol) else 0.0
    return {
        "passed": bool(max_v <= tolerance),
        "max_violation": max_v,
        "time_of_max_violation": float(t[mask][i]) if len(viol) else None,
    }


def reference_initial(signal, t0: float, dt: float) -> float:
    """The value of a reference signal just before the start time (where the loop
    is taken to be at rest): ``signal.values(t0 - dt / 2)``.

    Parameters
    ----------
    signal : cosim.signals signal
        The reference.
    t0 : float
        Start time [s].
    dt : float
        Communication step [s].

    Returns
    -------
    float
        r0 in the reference's unit.
    """
    return float(np.asarray(signal.values(np.array([t0 - 0.5 * dt])), float)[0])


#: Check outcomes: passed, failed, or incomplete (the run stopped before its stop time).
STATUSES = ("passed", "failed", "incomplete")


def evaluate(sc, res, display_units: dict | None = None, tick=None) -> tuple[list[dict], dict]:
    """Evaluate a scenario's checks on a run's result.

    Parameters
    ----------
    sc : cosim.scenario.Scenario
        The scenario (its checks, signals and experiment).
    res : cosim.master.Result
        The run. The envelope is exact when every communication step is recorded
        (``cosim.run`` records all for its checks); a result recorded every k steps
        is taken as a reference held over k steps.
    display_units : dict, optional
        ``{unit: (display unit, factor)}``: each check also reports
        ``max_violation``, ``max_abs_error`` and ``final_error`` in the display unit
        under ``<key>_<display unit>`` (e.g. ``max_violation_mm``).
    tick : callable, optional
        Called with no argument after each check (progress).

    Returns
    -------
    (list of dict, dict)
        One dict per check: name, kind, variable, unit, tolerance, ``status``
        (passed | failed | incomplete), ``passed`` (True only for passed),
        ``time_reached`` [s], the check's figures (``check_envelope`` or
        ``check_bounds``) over the part of the run there is; and ``{check name:
        (lower, upper, reference, variable)}`` arrays for the envelope plots.
    """
    display_units = display_units or {}
    ex = sc.experiment
    h = ex.step_size
    if len(res.time) > 2:  # a result recorded every k steps: the reference is held over k h
        h *= max(1, round(float(res.time[1] - res.time[0]) / h))
    reached = float(res.time[-1]) if len(res.time) else None
    complete = (res.status == "ok" and reached is not None
                and abs(reached - ex.stop_time) <= 1e-6 * ex.step_size)
    out, envelopes = [], {}
    for chk in sc.checks:
        x = np.asarray(res[chk.variable], float)
        unit = sc.variable(chk.variable).unit
        d = {"name": chk.name, "kind": chk.kind, "variable": chk.variable, "tolerance": chk.tolerance,
             "unit": unit or ""}
        if chk.kind == "envelope":
            d["signal"] = chk.signal
            sig = sc.signals[chk.signal].signal
            r0 = reference_initial(sig, ex.start_time, h)
            d["reference_initial"] = r0
            r = np.asarray(sig.values(res.time), float)
            if len(x) == 0:
                d.update(passed=False, max_violation=None)
            else:
                c = check_envelope(res.time, x, r, h, chk.lower, chk.upper, chk.tolerance, r0)
                lo, hi = c.pop("_bounds")
                envelopes[chk.name] = (lo, hi, r, x)
                d.update(c)
        else:
            d.update(min=chk.min, max=chk.max, t_start=chk.t_start if np.isfinite(chk.t_start) else None)
            d.update(check_bounds(res.time, x, chk.min, chk.max, chk.t_start, chk.tolerance)
                     if len(x) else {"passed": False, "max_violation": None})
        if not complete:
            d["passed"] = False
            d["status"] = "incomplete"
        else:
            d["status"] = "passed" if d["passed"] else "failed"
        d["time_reached"] = reached
        if unit and unit in display_units:
            du, f = display_units[unit]
            for k in ("max_violation", "final_error", "max_abs_error"):
                v = d.get(k)
                if v is not None:
                    d[f"{k}_{du}"] = v * float(f)
        out.append(d)
        if tick:
            tick()
    return out, envelopes
