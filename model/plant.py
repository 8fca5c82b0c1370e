"""Nonlinear single-rod EHA plant (docs/model.md, the nonlinear model).

Standard library only: this module runs inside the plant FMU.

States (SI): ``x_p`` [m], ``v_p`` [m/s], ``p_a``, ``p_b`` [Pa, absolute above tank],
``omega_m`` [rad/s]. Inputs, held over an outer step: ``u`` [V], ``K_i``
[m3/(s.Pa)], ``F_ext`` [N]. Discrete states: the V2 side joined to the auxiliary
circuit (``side``: ``SIDE_A`` cap side, ``SIDE_B`` rod side) and, for the ``ratio``
law, the motion direction.

Integration: classical RK4 on sub-steps of at most ``h_max``; within one sub-step
the dynamics are affine (the V2 side, the motion direction and the saturated
voltage are fixed), so RK4 is 4th-order accurate there. When the V2 side (p_L
leaving its hysteresis band) or, for ``ratio``, the sign of v_p changes inside a
sub-step, the crossing is located by regula falsi (Illinois variant) on the RK4
solution from the sub-step's start, to ~1e-10 of the sub-step, and the sub-step is
split there, so each piece keeps RK4's order.

The right-hand side is ``derivatives`` (with the leakage law ``leakage_flow``); the
V2 switching thresholds are ``switch_threshold``.
"""
from __future__ import annotations

import math

from .params import NOMINAL, EHAParams

__all__ = [
    "M3S_TO_LPM", "SIDE_A", "SIDE_B", "SUBSTEP_FRACTION", "MAX_SUBSTEPS", "SUBSTEP_LIMIT_MESSAGE",
    "POLL_SUBSTEPS", "StepRefused", "EHAPlant", "derivatives",
    "equilibrium", "fastest_rate", "leakage_flow", "switch_threshold",
]

SIDE_A = 0  # cap side a joined (p_L < 0, solenoid z): quadrants II, III
SIDE_B = 1  # rod side b joined (p_L > 0, solenoid y): quadrants I, IV

M3S_TO_LPM = 60000.0  # m3/s -> L/min

#: Largest RK4 sub-step as a fraction of the fastest time scale of the linear
#: dynamics (1/|lambda|max estimate). 0.3 keeps x_p within 1e-9 m of a tight
#: solve_ivp reference open loop over 15 s and at the stiffest corner of Table 1 (four
#: sub-steps per 1 ms step; 0.4 there gives 1.2e-9 m), and within 2e-9 m in the closed
#: loop over 15 s (tests/test_plant_accuracy.py); RK4 is stable to 2.8.
SUBSTEP_FRACTION = 0.3

#: Most RK4 sub-steps one ``advance`` takes: a longer step (one the caller cannot mean)
#: is refused with ``SUBSTEP_LIMIT_MESSAGE``, a printf format of the step [s] and this
#: limit. The C plant's header is generated with both (``fmu_build.native.generate``).
MAX_SUBSTEPS = 1e8
SUBSTEP_LIMIT_MESSAGE = "a step of %g s would take more than %g RK4 sub-steps; take smaller communication steps"

#: A step of more sub-steps than this polls ``advance``'s ``watch`` between chunks of
#: this many (about 40 ms of the Python plant).
POLL_SUBSTEPS = 10000


class StepRefused(ValueError):
    """``EHAPlant.advance`` refused a step (state unchanged); str(err) says why."""


def leakage_flow(K_i: float, p_a: float, p_b: float) -> float:
    """Internal leakage across the piston seal, from chamber a to chamber b.

    Parameters
    ----------
    K_i : float
        Leakage coefficient [m3/(s Pa)].
    p_a, p_b : float
        Chamber pressures [Pa].

    Returns
    -------
    float
        Leakage flow Q_l = K_i (p_a - p_b) [m3/s].
    """
    return K_i * (p_a - p_b)


def derivatives(p: EHAParams, x, v, pa, pb, w, u_sat, K_i, F_ext, side, extending):
    """State derivative of the plant in one mode.

    Pure function of its arguments, the plant's one right-hand side: the RK4 stepper
    (``EHAPlant``), the linearization (``model.linear``) and the scipy reference in
    the tests evaluate it. The C port (``fmu_build/native/c/eha_plant.c``) evaluates
    the same terms in the same order (multiplying by 1/C and 1/M, the external force
    folded into M g + F_ext), so the two agree to the bit (tests/native/).

    Parameters
    ----------
    p : EHAParams
        Parameter set (SI).
    x, v, pa, pb, w : float
        State: position [m], velocity [m/s], chamber pressures [Pa], motor speed [rad/s].
    u_sat : float
        The already saturated motor voltage [V].
    K_i : float
        Leakage coefficient [m3/(s Pa)].
    F_ext : float
        External force along +x [N].
    side : int
        ``SIDE_A`` or ``SIDE_B``, the V2 side joined to the auxiliary circuit.
    extending : bool
        Selects the ``ratio`` makeup law's extension branch (ignored for ``charge``).

    Returns
    -------
    tuple of 5 floats
        (x' [m/s], v' [m/s2], p_a' [Pa/s], p_b' [Pa/s], w' [rad/s2]).
    """
    A_a, alpha = p.A_a, p.alpha
    aA = alpha * A_a
    M = p.m_rod + p.m_L
    Q_p = p.V_d * w
    Q_l = leakage_flow(K_i, pa, pb)
    Q_ac = Q_bc = 0.0
    if p.makeup == "ratio" and extending:
        if side == SIDE_B:
            Q_bc = (1.0 - alpha) * (Q_p - Q_l)
        else:
            Q_ac = (1.0 - alpha) * (Q_p - Q_l) / alpha
    elif side == SIDE_B:
        Q_bc = p.K_b * (p.p_c - pb)
    else:
        Q_ac = p.K_a * (p.p_c - pa)
    Cinv = 1.0 / p.C
    return (
        v,
        (A_a * pa - aA * pb - p.f * v + (M * p.g + F_ext) - p.k * x) * (1.0 / M),
        (Q_p + Q_ac - A_a * v - Q_l) * Cinv,
        (-Q_p + Q_bc + aA * v + Q_l) * Cinv,
        p.tau_m * (p.K_m * u_sat - w),
    )


def switch_threshold(p: EHAParams, side: int) -> float:
    """The load pressure at which V2 leaves ``side`` (the edge of its hysteresis band).

    Parameters
    ----------
    p : EHAParams
        Parameter set (SI).
    side : int
        ``SIDE_A`` or ``SIDE_B``, the side joined now.

    Returns
    -------
    float
        p_L [Pa]: on ``SIDE_B`` the valve switches to a when p_L falls below
        -p_hys/2, on ``SIDE_A`` to b when p_L rises above +p_hys/2.
    """
    half = 0.5 * p.p_hys
    return -half if side == SIDE_B else half


def equilibrium(p: EHAParams, x_p0: float | None = None, K_i: float = 0.0, F_ext: float = 0.0):
    """Static equilibrium of the plant at a position.

    The low side sits at p_c, the high side balances spring, gravity and F_ext;
    omega_m is the pump speed that feeds the leakage (0 for K_i = 0).

    Parameters
    ----------
    p : EHAParams
        Parameter set (SI).
    x_p0 : float, optional
        Position [m]; default ``p.x_p0``.
    K_i : float
        Leakage coefficient [m3/(s Pa)].
    F_ext : float
        External force along +x [N].

    Returns
    -------
    tuple
        (x [m], v [m/s], p_a [Pa], p_b [Pa], omega_m [rad/s], side (``SIDE_A`` or
        ``SIDE_B``)).
    """
    x0 = p.x_p0 if x_p0 is None else x_p0
    M = p.m_rod + p.m_L
    p_L = (p.k * x0 - M * p.g - F_ext) / p.A_a
    if p_L >= 0.0:
        side, pb = SIDE_B, p.p_c
        pa = p_L + p.alpha * pb
    else:
        side, pa = SIDE_A, p.p_c
        pb = (pa - p_L) / p.alpha
    w = leakage_flow(K_i, pa, pb) / p.V_d
    return x0, 0.0, pa, pb, w, side


def fastest_rate(p: EHAParams, K_i: float = 0.0) -> float:
    """Upper estimate of the largest abs(eigenvalue) of the linear dynamics.

    Hydraulic natural frequency with both chambers compressed, plus the pressure
    relaxation rates of the auxiliary circuit and the leak, plus mechanical
    damping and the motor corner; summed so it bounds each contribution.

    Parameters
    ----------
    p : EHAParams
        Parameter set (SI).
    K_i : float
        Leakage coefficient [m3/(s Pa)].

    Returns
    -------
    float
        Rate [1/s].
    """
    M = p.m_rod + p.m_L
    w_h = math.sqrt((1.0 + p.alpha**2) * p.A_a**2 / (M * p.C))
    relax = (max(p.K_a, p.K_b) + 2.0 * K_i) / p.C
    return w_h + relax + p.f / M + p.tau_m


class EHAPlant:
    """The nonlinear plant with an ``advance(dt)`` integrator.

    Parameters
    ----------
    params : EHAParams
        Parameter set (SI).
    h_max : float
        Bound on the internal RK4 sub-step [s]; 0 picks it from ``fastest_rate``
        (``SUBSTEP_FRACTION`` of the fastest time scale) on every outer step, so
        changed parameters or K_i are honoured.
    u : float
        Initial motor voltage [V].
    K_i : float, optional
        Initial leakage coefficient [m3/(s Pa)] (default ``params.K_i``).
    F_ext : float
        Initial external force along +x [N].

    Examples
    --------
    One second at 2 V from rest, nominal parameters:

    >>> from model.plant import EHAPlant
    >>> plant = EHAPlant(u=2.0)
    >>> for _ in range(100):
    ...     plant.advance(0.01)
    >>> round(plant.t, 9), round(plant.x_p, 6), round(plant.v_p, 6), plant.quadrant
    (1.0, 0.02451, 0.024963, 1)
    """

    def __init__(self, params: EHAParams = NOMINAL, h_max: float = 0.0,
                 u: float = 0.0, K_i: float | None = None, F_ext: float = 0.0):
        self.params = params
        self.h_max = _finite("h_max", h_max, minimum=0.0)
        self.u = 0.0
        self.K_i = params.K_i
        self.F_ext = 0.0
        self.set_inputs(u=u, K_i=params.K_i if K_i is None else K_i, F_ext=F_ext)
        self.reset()

    # -- inputs and state ------------------------------------------------------------
    def set_inputs(self, u: float | None = None, K_i: float | None = None,
                   F_ext: float | None = None) -> None:
        """Set the held inputs (None: unchanged).

        Parameters
        ----------
        u : float, optional
            Motor voltage [V].
        K_i : float, optional
            Leakage coefficient [m3/(s Pa)], >= 0.
        F_ext : float, optional
            External force along +x [N].

        Raises
        ------
        ValueError
            Naming the input for NaN/inf or a negative K_i.
        """
        if u is not None:
            self.u = _finite("u", u)
        if K_i is not None:
            self.K_i = _finite("K_i", K_i, minimum=0.0)
        if F_ext is not None:
            self.F_ext = _finite("F_ext", F_ext)

    def reset(self) -> None:
        """Back to rest at static equilibrium at x_p0 with the current inputs."""
        x, v, pa, pb, w, side = equilibrium(self.params, K_i=self.K_i, F_ext=self.F_ext)
        self.x_p, self.v_p, self.p_a, self.p_b, self.omega_m = x, v, pa, pb, w
        self.side = side
        self.extending = True
        self.t = 0.0
        self.cavitation = False  # during the last advance
        self.cavitation_count = 0  # sub-steps clamped since reset

    def get_state(self) -> dict:
        """The whole internal state as plain JSON types.

        Returns
        -------
        dict
            "x" (x_p [m], v_p [m/s], p_a [Pa], p_b [Pa], omega_m [rad/s]), "side", "extending",
            "t" [s], "inputs" (u [V], K_i [m3/(s Pa)], F_ext [N]), "cavitation",
            "cavitation_count".
        """
        return {
            "x": [self.x_p, self.v_p, self.p_a, self.p_b, self.omega_m],
            "side": self.side,
            "extending": self.extending,
            "t": self.t,
            "inputs": [self.u, self.K_i, self.F_ext],
            "cavitation": self.cavitation,
            "cavitation_count": self.cavitation_count,
        }

    def set_state(self, s: dict) -> None:
        """Restore a state from ``get_state``.

        Parameters
        ----------
        s : dict
            As returned by ``get_state``.
        """
        self.x_p, self.v_p, self.p_a, self.p_b, self.omega_m = (float(c) for c in s["x"])
        self.side = int(s["side"])
        self.extending = bool(s["extending"])
        self.t = float(s["t"])
        self.u, self.K_i, self.F_ext = (float(c) for c in s["inputs"])
        self.cavitation = bool(s["cavitation"])
        self.cavitation_count = int(s["cavitation_count"])

    # -- outputs --------------------------------------------------------------------
    @property
    def p_L(self) -> float:
        """Load pressure p_a - alpha p_b [Pa]."""
        return self.p_a - self.params.alpha * self.p_b

    @property
    def Q_l(self) -> float:
        """Leakage flow a -> b [m3/s] (``leakage_flow``)."""
        return leakage_flow(self.K_i, self.p_a, self.p_b)

    @property
    def Q_l_lpm(self) -> float:
        """Leakage flow a -> b [L/min]."""
        return self.Q_l * M3S_TO_LPM

    @property
    def quadrant(self) -> int:
        """Article quadrant 1-4 (docs/model.md, quadrants) from motion and the V2 side."""
        v = self.v_p if self.v_p != 0.0 else self.omega_m
        extending = v >= 0.0
        if self.side == SIDE_B:
            return 1 if extending else 4
        return 2 if extending else 3

    def substep(self) -> float:
        """The RK4 sub-step used for the current parameters and K_i.

        Returns
        -------
        float
            Sub-step [s].
        """
        auto = SUBSTEP_FRACTION / fastest_rate(self.params, self.K_i)
        return min(auto, self.h_max) if self.h_max > 0.0 else auto

    # -- integration ----------------------------------------------------------------
    def advance(self, dt: float, watch=None) -> None:
        """Integrate with the inputs held; sets ``cavitation``.

        Parameters
        ----------
        dt : float
            Step [s], > 0.
        watch : callable, optional
            For a step of more than ``POLL_SUBSTEPS`` sub-steps: ``watch()`` is a context
            manager giving a poll function, called between chunks of ``POLL_SUBSTEPS``;
            when it returns a reason (a true value) the step is abandoned.

        Raises
        ------
        StepRefused
            The step needs more than ``MAX_SUBSTEPS`` sub-steps, or ``watch`` stopped
            it; the state is unchanged.
        """
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"advance: step dt must be > 0 and finite, got {dt!r}")
        x = dt / self.substep() - 1e-9
        if not x <= MAX_SUBSTEPS:
            raise StepRefused(SUBSTEP_LIMIT_MESSAGE % (dt, MAX_SUBSTEPS))
        n = max(1, math.ceil(x))
        h = dt / n
        u_sat = min(max(self.u, -self.params.u_max), self.params.u_max)
        y = (self.x_p, self.v_p, self.p_a, self.p_b, self.omega_m)
        if n <= POLL_SUBSTEPS or watch is None:
            self.cavitation = False
            for _ in range(n):
                y = self._substep(y, h, u_sat)
        else:
            y = self._watched(y, h, u_sat, n, watch)
        self.x_p, self.v_p, self.p_a, self.p_b, self.omega_m = y
        self.t += dt

    def _watched(self, y, h, u_sat, n, watch):
        """``n`` sub-steps from ``y`` in chunks, polling ``watch``; refused: state restored."""
        saved = self.get_state()
        self.cavitation = False
        with watch() as stopped:
            for done in range(0, n, POLL_SUBSTEPS):
                for _ in range(min(POLL_SUBSTEPS, n - done)):
                    y = self._substep(y, h, u_sat)
                reason = stopped()
                if reason:
                    self.set_state(saved)
                    raise StepRefused(f"a step of {n * h:g} s stopped after {min(n, done + POLL_SUBSTEPS)} of {n} RK4 "
                                      f"sub-steps ({reason}); the state is kept")
        return y

    def _event_values(self, y) -> tuple[float, float]:
        """Distances to the mode boundaries, > 0 while inside the current mode.

        (V2: p_L against the hysteresis threshold [Pa]; ratio law: the velocity in the
        current direction [m/s], +inf for charge.)
        """
        pL = y[2] - self.params.alpha * y[3]
        thr = switch_threshold(self.params, self.side)
        gp = (pL - thr) if self.side == SIDE_B else (thr - pL)
        if self.params.makeup != "ratio":
            return gp, math.inf
        # The ratio law's extension branch holds for v > 0, retraction for v <= 0.
        gv = y[1] if self.extending else (1e-300 - y[1])
        return gp, gv

    def _substep(self, y, h, u_sat):
        """One RK4 sub-step of length h, split where the mode changes.

        The crossing is located by regula falsi (Illinois) on RK4 from the start, so
        the switch time is exact to ~1e-9 h and each piece stays 4th-order accurate.
        """
        remaining = h
        for _ in range(16):  # bounded number of mode changes in one sub-step
            y1 = self._rk4(y, remaining, u_sat, self.side, self.extending)
            gp1, gv1 = self._event_values(y1)
            if gp1 > 0.0 and gv1 > 0.0:
                return self._clamp(y1)
            # Event function: whichever boundary is crossed; scale-free via min of
            # each component normalized by its value at the start.
            gp0, gv0 = self._event_values(y)
            use_v = gv1 <= 0.0 and (gp1 > 0.0 or gv1 / gv0 < gp1 / gp0)

            def g(z, use_v=use_v):
                a, b = self._event_values(z)
                return b if use_v else a

            lo, hi, glo, ghi = 0.0, 1.0, (gv0 if use_v else gp0), (gv1 if use_v else gp1)
            yhi = y1
            side = 0
            for _ in range(60):
                if hi - lo <= 1e-10:
                    break
                theta = (lo * ghi - hi * glo) / (ghi - glo) if ghi != glo else 0.5 * (lo + hi)
                if not lo < theta < hi:
                    theta = 0.5 * (lo + hi)
                ym = self._rk4(y, theta * remaining, u_sat, self.side, self.extending)
                gm = g(ym)
                if gm > 0.0:
                    lo, glo = theta, gm
                    if side == -1:
                        ghi *= 0.5
                    side = -1
                else:
                    hi, ghi, yhi = theta, gm, ym
                    if side == 1:
                        glo *= 0.5
                    side = 1
                if abs(gm) <= 1e-12 * (abs(glo) + abs(ghi)):
                    break
            gp, gv = self._event_values(yhi)
            if gp <= 0.0:
                self.side = SIDE_A if self.side == SIDE_B else SIDE_B
            if gv <= 0.0:
                self.extending = not self.extending
            y = yhi
            remaining *= 1.0 - hi
            if remaining <= 1e-12 * h:
                return self._clamp(y)
        # Chattering (p_hys = 0 at p_L = 0, say): finish the sub-step in the mode
        # reached rather than drop the remaining time.
        return self._clamp(self._rk4(y, remaining, u_sat, self.side, self.extending))

    def _clamp(self, y):
        x, v, pa, pb, w = y
        if pa < 0.0 or pb < 0.0:
            self.cavitation = True
            self.cavitation_count += 1
            pa, pb = max(pa, 0.0), max(pb, 0.0)
        return x, v, pa, pb, w

    def _rk4(self, y, h, u_sat, side, extending):
        """One classical RK4 step of length h of ``derivatives`` in the given mode."""
        p, K_i, F_ext = self.params, self.K_i, self.F_ext
        x, v, pa, pb, w = y
        h2 = 0.5 * h
        a1, b1, c1, d1, e1 = derivatives(p, x, v, pa, pb, w, u_sat, K_i, F_ext, side, extending)
        a2, b2, c2, d2, e2 = derivatives(p, x + h2 * a1, v + h2 * b1, pa + h2 * c1, pb + h2 * d1, w + h2 * e1,
                                         u_sat, K_i, F_ext, side, extending)
        a3, b3, c3, d3, e3 = derivatives(p, x + h2 * a2, v + h2 * b2, pa + h2 * c2, pb + h2 * d2, w + h2 * e2,
                                         u_sat, K_i, F_ext, side, extending)
        a4, b4, c4, d4, e4 = derivatives(p, x + h * a3, v + h * b3, pa + h * c3, pb + h * d3, w + h * e3,
                                         u_sat, K_i, F_ext, side, extending)
        h6 = h / 6.0
        return (
            x + h6 * (a1 + 2.0 * (a2 + a3) + a4),
            v + h6 * (b1 + 2.0 * (b2 + b3) + b4),
            pa + h6 * (c1 + 2.0 * (c2 + c3) + c4),
            pb + h6 * (d1 + 2.0 * (d2 + d3) + d4),
            w + h6 * (e1 + 2.0 * (e2 + e3) + e4),
        )


def _finite(name: str, value, minimum: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"input {name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"input {name} must be finite, got {value!r}")
    if minimum is not None and value < minimum:
        raise ValueError(f"input {name} must be >= {minimum}, got {value!r}")
    return value
