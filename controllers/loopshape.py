"""Automatic QFT loop shaping: a fault-tolerant controller of G_FTC's structure with
less high-frequency gain, and its prefilter.

Structures (as Eqs 29 and 32):

    G = K (s/z1 + 1)(s/z2 + 1) / (s (s/p1 + 1)(s/p2 + 1))
    F = (s/z1 + 1)(s/z2 + 1)(s/z3 + 1) / ((s/p1 + 1)(s/p2 + 1)(s/p3 + 1))

1. ``shape_controller_on_set``: minimize dB abs(G(j W_HF)) over log10(K, z1, z2, p1, p2)
   with scipy's COBYLA from G_FTC, every peak and spread spec of
   ``controllers.specs`` evaluated directly on the leaky vertex set (1536 plants) in
   the loop and kept with margins (peak: abs <= limit - margin; spread: at most
   (1 - margin) of the allowed dB spread below 30 rad/s), the slowest closed-loop pole
   left of ``pole_max``. (Keeping L0 = G P0 outside the bounds of
   ``controllers.bounds`` instead finds little: those are conservative at discrete
   frequencies and G_FTC already touches them.)
2. ``shape_prefilter``: F minimizing the largest step-response excess over the
   T_L/T_U envelope (``controllers.verify.verify_time``'s envelope and responses) on
   the vertex set, subject to the frequency-domain tracking misses over the 3-level
   grid being no larger than G_FTC/F_FTC's (SLSQP, epigraph form).
3. ``assess``/``spec_checks``: the pair (corners rounded to 4 digits) verified with
   ``controllers.verify`` over the 87 480-plant grid, continuous and ZOH at TS, and
   its steps over the vertex set at a tolerance of STEP_TOL of the step.
   ``design`` runs 1-3 over ``LADDER`` (margins growing) and keeps the first pair
   meeting every spec, and also steps the nonlinear plant (``controllers.closed_loop``).

The acceptance ("meets every spec"): every peak spec strictly, continuous and ZOH;
every loop stable; Eq 30 within EQ30_TOL_DB; the tracking misses below T_L (w <= W_LOW
and above), above T_U no larger than G_FTC/F_FTC's (+TRACK_TOL_DB); no step outside
the envelope by more than STEP_TOL. The published pair itself misses the printed
tracking bounds a little (docs/model.md, the QFT designs), hence the relative form.

``python -m controllers.loopshape [--out DIR]`` writes ``loopshape.json`` and
``loopshape.md`` (comparison with G_FTC/F_FTC) under DIR (default build/qft_LS).
``controllers.designs.G_LS``/``F_LS`` are that run's result, the delivered pair
(design "LS" of ``controllers.designs.REGISTRY``); the tests re-verify them.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import optimize, signal

from model.cli import CommandParser

from . import batchlti as bl
from . import designs
from . import specs as sp
from .designs import F_LS, G_LS, CornerTF
from .discrete import tustin
from .uncertainty import design_set, nominal, vertices
from .verify import (
    W_DEFAULT,
    Loop,
    as_tf,
    closed_loop_tf_rows,
    progress_bar,
    table,
    verify_frequency,
    verify_time,
)

__all__ = [
    "EQ30_TOL_DB", "F_LS", "G_LS", "LADDER", "STEP_TOL", "TRACK_TOL_DB", "TS", "W_HF", "W_LOW",
    "W_TRACK", "Assessment", "TrackingLimits", "assess", "controller", "design", "gain_figures",
    "hf_gain_db", "main", "margins", "meets_specs", "nonlinear_steps", "prefilter", "report",
    "shape_controller_on_set", "shape_prefilter", "spec_checks",
]

#: Frequency [rad/s] at which the high-frequency gain is minimized.
W_HF = 100.0
#: Frequencies [rad/s] of the tracking checks: the verify grid, dense at the resonance.
W_TRACK = np.unique(np.r_[W_DEFAULT, np.geomspace(60.0, 120.0, 121)])
#: Split [rad/s] of the below-T_L misses: G_FTC's 2.7-6.4 rad/s band and the one
#: above 200 rad/s (T_L's double pole) are judged separately.
W_LOW = 30.0
#: Sample time [s] of the discrete verification.
TS = 1e-3
#: Step-response tolerance (fraction of the step) and numerical tolerances [dB].
STEP_TOL = 0.01
EQ30_TOL_DB = 0.01
TRACK_TOL_DB = 0.01
#: Margin settings tried in turn: per spec name (peak specs: ratio below the limit;
#: spread specs: fraction of the allowed dB spread) and "pole_max" [1/s].
LADDER = (
    {"stability": 0.02, "sensitivity": 0.02, "tracking": 0.02, "pole_max": -0.3},
    {"stability": 0.05, "sensitivity": 0.02, "tracking": 0.05, "pole_max": -0.4},
    {"stability": 0.1, "sensitivity": 0.05, "tracking": 0.1, "pole_max": -0.5},
)
DEFAULT_OUT = Path("build/qft_LS")
#: The envelope spec (Eq 25) whose misses the acceptance compares with G_FTC/F_FTC's.
_ENV = sp.by_kind("envelope")[0].name


def controller(x) -> CornerTF:
    """G of the Eq 29 structure from its log corners.

    Parameters
    ----------
    x : array_like of 5 floats
        log10 of (K [V/m s^-1], z1, z2, p1, p2 [rad/s]).

    Returns
    -------
    CornerTF
    """
    K, z1, z2, p1, p2 = 10 ** np.asarray(x, float)
    return CornerTF(float(K), (float(z1), float(z2)), (float(p1), float(p2)), n_int=1)


def _x_of(G: CornerTF):
    return np.log10([G.gain, *G.zeros, *G.poles])


def hf_gain_db(G, w=W_HF) -> float:
    """High-frequency gain of a controller.

    Parameters
    ----------
    G : CornerTF
        Controller [V/m].
    w : float
        Frequency [rad/s].

    Returns
    -------
    float
        20 log10 abs(G(jw)) [dB re 1 V/m].
    """
    return float(20 * np.log10(abs(G(1j * w))))


def shape_controller_on_set(pset, x0=None, margins: dict | None = None, pole_max: float = -0.3,
                            w=None, maxiter: int = 3000, specs=sp.SPECS) -> CornerTF:
    """Minimize dB abs(G(j W_HF)) with the specs checked directly on a set (COBYLA).

    Every peak spec holds with its margin (abs(response) <= limit - margin), every
    spread spec below 30 rad/s within (1 - margin) of its allowed dB spread (relative:
    both sides vanish as w -> 0, the integrator makes every T(0) = 1), and every loop is
    stable with its slowest pole left of ``pole_max``.

    Parameters
    ----------
    pset : PlantSet
        The plants checked in the loop (e.g. the leaky vertex set).
    x0 : array_like of 5 floats, optional
        Start log10(K, z1, z2, p1, p2) (default G_FTC's).
    margins : dict, optional
        Margin per spec name (default 0.02 for peak specs, 0 for spread specs).
    pole_max : float
        Largest accepted real part of a closed-loop pole [1/s].
    w : array_like, optional
        Frequencies of the checks [rad/s] (default 160 from 0.01 to 300).
    maxiter : int
        COBYLA iterations.
    specs : tuple of Spec
        The specs (``controllers.specs.SPECS``).

    Returns
    -------
    CornerTF
        G of the Eq 29 structure [V/m]; RuntimeError if none is feasible.
    """
    margins = dict(margins or {})
    x0 = _x_of(designs.G_FTC) if x0 is None else np.asarray(x0, float)
    w = np.logspace(-2, np.log10(300.0), 160) if w is None else np.asarray(w, float)
    wt = w <= 30.0
    peaks, spreads = sp.by_kind("peak", specs), sp.by_kind("spread", specs)
    allowed = {s.name: sp.allowed_spread_db(s, w[wt]) for s in spreads}

    def cons(x):
        loop = Loop(pset, controller(x), designs.F_FTC)  # F plays no part here
        L, P, G, F = loop.parts(slice(None), w)
        c = [s.limit - margins.get(s.name, 0.02) - s.magnitude(L, P, G, None).max()
             for s in peaks]
        for s in spreads:
            d = 20 * np.log10(s.magnitude(L[:, wt], P[:, wt], G[..., wt], None))
            c.append(-(np.ptp(d, axis=0) - (1.0 - margins.get(s.name, 0.0)) * allowed[s.name]).max())
        c.append(pole_max - np.nanmax(loop.poles().real))
        # corners ordered and within 0.01..1000 rad/s
        return np.r_[np.minimum(c, 50.0), x[2] - x[1], x[4] - x[3], x[1:] + 2.0, 3.0 - x[1:]]

    res = optimize.minimize(lambda x: hf_gain_db(controller(x)), x0, method="COBYLA",
                            constraints=[{"type": "ineq", "fun": cons}],
                            options={"maxiter": maxiter, "rhobeg": 0.1, "tol": 1e-4})
    if np.min(cons(res.x)) < -1e-3:
        raise RuntimeError(f"loop shaping found no feasible controller: {res.message}")
    return controller(res.x)


def prefilter(x) -> CornerTF:
    """F of the Eq 32 structure (unit DC gain) from its log corners.

    Parameters
    ----------
    x : array_like of 6 floats
        log10 of (z1, z2, z3, p1, p2, p3) [rad/s].

    Returns
    -------
    CornerTF
    """
    c = 10 ** np.asarray(x, float)
    return CornerTF(1.0, tuple(map(float, c[:3])), tuple(map(float, c[3:])))


@dataclass
class TrackingLimits:
    """Largest accepted frequency-domain tracking misses (those of G_FTC/F_FTC).

    Parameters
    ----------
    below_TL_low : float
        F T below T_L at w <= W_LOW [dB].
    below_TL_high : float
        F T below T_L at w > W_LOW (T_L's double pole at 200 rad/s) [dB].
    above_TU : float
        F T above T_U at any w (the hydraulic resonance) [dB].
    """

    below_TL_low: float      # F T below T_L, w <= W_LOW
    below_TL_high: float     # F T below T_L, w > W_LOW (T_L's double pole at 200 rad/s)
    above_TU: float          # F T above T_U, any w (the hydraulic resonance)

    @classmethod
    def of(cls, ver) -> TrackingLimits:
        """The misses of a verification (0 where none).

        Parameters
        ----------
        ver : Verification
            A result of ``controllers.verify.verify_frequency``.

        Returns
        -------
        TrackingLimits
        """
        lo = [b.worst.value for b in ver.bands[f"{_ENV}:below"] if b.worst.w <= W_LOW]
        hi = [b.worst.value for b in ver.bands[f"{_ENV}:below"] if b.worst.w > W_LOW]
        up = [b.worst.value for b in ver.bands[f"{_ENV}:above"]]
        return cls(max(lo, default=0.0), max(hi, default=0.0), max(up, default=0.0))

    def allowed(self, w):
        """Allowed misses at some frequencies.

        Parameters
        ----------
        w : ndarray
            Frequencies [rad/s].

        Returns
        -------
        below : ndarray
            Allowed dB below T_L at w.
        above : float
            Allowed dB above T_U.
        """
        return np.where(w <= W_LOW, self.below_TL_low, self.below_TL_high), self.above_TU


def shape_prefilter(G, pset, steps, limits: TrackingLimits, x0=None, inset_db: float = 0.15,
                    decimate: int = 2, maxiter: int = 200):
    """F (Eq 32 structure) for the time-domain envelope and the frequency tracking at once.

    Minimizes gamma, the largest step-response excess over the T_L/T_U envelope
    (fraction of the step) of the members of ``steps`` (e.g. the leaky vertex set),
    subject to the frequency-domain tracking misses over ``pset`` staying ``inset_db``
    inside ``limits`` on ``W_TRACK`` (the inset covers the resonance peaks between grid
    points, which ``verify`` refines). SLSQP on the epigraph
    form, from F_FTC. The step responses of G P/(1 + G P) come from
    ``controllers.verify`` once; F is applied to them as a Tustin filter at the
    (decimated) step of ``verify_time``, exact to O(dt^2) (re-checked exactly after).

    Parameters
    ----------
    G : CornerTF
        The controller [V/m].
    pset : PlantSet
        Set of the frequency-domain tracking checks.
    steps : PlantSet
        Set of the step responses.
    limits : TrackingLimits
        Accepted tracking misses [dB].
    x0 : array_like of 6 floats, optional
        Start log10(z1, z2, z3, p1, p2, p3) (default F_FTC's).
    inset_db : float
        Inset of the frequency constraints [dB].
    decimate : int
        Time-grid decimation of the step responses.
    maxiter : int
        SLSQP iterations.

    Returns
    -------
    F : CornerTF
        The prefilter (unit DC gain).
    gamma : float
        Its largest step excess over the envelope (fraction of the step).
    """
    one = CornerTF(1.0)
    r = verify_frequency(pset, G, one, w=W_TRACK)
    T_min, T_max, tl, tu = (r.curves[f"{_ENV}_{k}"] for k in ("min", "max", "lower", "upper"))
    a_lo, a_hi = limits.allowed(r.w)
    ref = verify_time(steps[:1], G, one)
    t = ref.t[::decimate]
    lo, hi = ref.envelope[0][::decimate], ref.envelope[1][::decimate]
    y_T = bl.step_rows(*closed_loop_tf_rows(steps, G, one), t)
    dt = t[1] - t[0]

    def parts(x):
        Fx = prefilter(x)
        bz, az = tustin(Fx.num(), Fx.den(), dt)
        y = signal.lfilter(bz, az, y_T, axis=1)
        e_t = np.maximum(y - hi, lo - y).max(axis=1)
        fd = 20 * np.log10(np.abs(Fx(1j * r.w)))
        e_f = np.r_[tl - (T_min + fd) - (a_lo - inset_db), (T_max + fd) - tu - (a_hi - inset_db)]
        return e_t, e_f

    x0 = np.log10([*designs.F_FTC.zeros, *designs.F_FTC.poles]) if x0 is None else x0
    z0 = np.r_[x0, parts(x0)[0].max()]

    def cons(z):
        e_t, e_f = parts(z[:6])
        return -np.r_[e_t - z[6], e_f]

    res = optimize.minimize(lambda z: z[6], z0, method="SLSQP",
                            constraints=[{"type": "ineq", "fun": cons}],
                            bounds=[(-2.0, 3.5)] * 6 + [(-1.0, 1.0)],
                            options={"maxiter": maxiter, "ftol": 1e-7})
    e_t, e_f = parts(res.x[:6])
    if e_f.max() > 1e-3:
        raise RuntimeError(f"prefilter misses the tracking limits by {e_f.max():.3g} dB: "
                           f"{res.message}")
    return prefilter(res.x[:6]), float(e_t.max())
def margins(G) -> dict:
    """Gain and phase margins of the nominal loop G P0 (python-control).

    Parameters
    ----------
    G : CornerTF
        Controller [V/m].

    Returns
    -------
    dict
        gain_margin_db [dB], phase_margin_deg [deg], w_phase_crossover and
        w_gain_crossover [rad/s].
    """
    import control

    num_P, den_P = nominal().coefficients()
    L = control.tf(np.trim_zeros(num_P[0], "f"), np.trim_zeros(den_P[0], "f")) * \
        control.tf(*as_tf(G))
    gm, pm, wcg, wcp = control.margin(L)
    return {"gain_margin_db": float(20 * np.log10(gm)) if np.isfinite(gm) else float("inf"),
            "phase_margin_deg": float(pm), "w_phase_crossover": float(wcg),
            "w_gain_crossover": float(wcp)}


def gain_figures(G) -> dict:
    """Gain figures of a controller at high frequency.

    Parameters
    ----------
    G : CornerTF
        Controller [V/m].

    Returns
    -------
    dict
        db_at_10, db_at_100 (dB abs(G) at 10 and 100 rad/s), max_db_above_10 [dB] and
        w_max_above_10 [rad/s].
    """
    w = np.geomspace(10.0, 1e4, 2001)
    m = 20 * np.log10(np.abs(G(1j * w)))
    return {"db_at_10": hf_gain_db(G, 10.0), "db_at_100": hf_gain_db(G, 100.0),
            "max_db_above_10": float(m.max()), "w_max_above_10": float(w[m.argmax()])}


def _round(c: CornerTF, digits: int = 4) -> CornerTF:
    r = lambda v: float(f"{v:.{digits}g}")  # noqa: E731
    return CornerTF(r(c.gain), tuple(map(r, c.zeros)), tuple(map(r, c.poles)), c.n_int)


@dataclass
class Assessment:
    """Verification of one (G, F) pair: continuous and sampled over the full set, steps.

    Parameters
    ----------
    G : CornerTF
        Controller [V/m].
    F : CornerTF
        Prefilter.
    cont : Verification
        Continuous verification over the full grid.
    zoh : Verification
        The same with the ZOH plant and Tustin G, F at TS.
    steps : TimeCheck
        Step responses over the leaky vertex set.
    """

    G: CornerTF
    F: CornerTF
    cont: object          # controllers.verify.Verification, continuous, full grid
    zoh: object           # the same, ZOH plant with Tustin G, F at TS
    steps: object         # controllers.verify.TimeCheck on the leaky vertex set

    def misses(self) -> TrackingLimits:
        """The tracking misses of the continuous verification.

        Returns
        -------
        TrackingLimits
            Misses [dB] (0 where none).
        """
        return TrackingLimits.of(self.cont)


def assess(G, F, pset, steps, label: str, Ts: float = TS) -> Assessment:
    """Verify a pair with ``controllers.verify``.

    Parameters
    ----------
    G, F : CornerTF
        Controller [V/m] and prefilter.
    pset : PlantSet
        Set of the frequency-domain checks (continuous and ZOH at ``Ts``).
    steps : PlantSet
        Set of the step responses (tolerance ``STEP_TOL``).
    label : str
        Name in reports.
    Ts : float
        Sample time [s].

    Returns
    -------
    Assessment
    """
    cont = verify_frequency(pset, G, F, w=W_TRACK, label=label)
    cont.time = verify_time(steps, G, F, tol=STEP_TOL)
    zoh = verify_frequency(pset, G, F, w=W_TRACK, Ts=Ts, label=f"{label}, zoh {Ts * 1e3:g} ms")
    return Assessment(G, F, cont, zoh, cont.time)


def spec_checks(a: Assessment, limits: TrackingLimits,
                specs=sp.SPECS) -> list[tuple[str, str, str, bool]]:
    """Rows of the acceptance of a design (see the module docstring).

    Parameters
    ----------
    a : Assessment
        The verified pair.
    limits : TrackingLimits
        Accepted tracking misses [dB] (G_FTC/F_FTC's).
    specs : tuple of Spec
        The registry; every peak spec gives a row.

    Returns
    -------
    list of (str, str, str, bool)
        (spec, value, limit, met).
    """
    c, z, tc = a.cont, a.zoh, a.steps
    m = a.misses()
    tol = limits.__class__(*(v + TRACK_TOL_DB for v in vars(limits).values()))
    rows = [
        ("closed loop stable, continuous", f"max Re p = {c.worst_pole.value:.3f} 1/s", "< 0",
         c.stable),
        (f"closed loop stable, ZOH {z.Ts * 1e3:g} ms", f"max abs z = {z.worst_pole.value:.6f}",
         "< 1", z.stable),
        *((f"{s.equation} {s.label} excess",
           f"{c.worst[s.name].value:+.4f} dB at {c.worst[s.name].w:.3g} rad/s",
           f"<= {EQ30_TOL_DB} dB", c.worst[s.name].value <= EQ30_TOL_DB)
          for s in sp.by_kind("spread", specs)),
        (f"F T below T_L, w <= {W_LOW:g} rad/s", f"{m.below_TL_low:.2f} dB",
         f"<= {limits.below_TL_low:.2f} dB", m.below_TL_low <= tol.below_TL_low),
        (f"F T below T_L, w > {W_LOW:g} rad/s", f"{m.below_TL_high:.2f} dB",
         f"<= {limits.below_TL_high:.2f} dB", m.below_TL_high <= tol.below_TL_high),
        ("F T above T_U", f"{m.above_TU:.2f} dB", f"<= {limits.above_TU:.2f} dB",
         m.above_TU <= tol.above_TU),
        (f"steps outside envelope (tol {100 * tc.tol:g} %)",
         f"{tc.n_outside} of {tc.excess.size}; worst {100 * tc.worst.value:.2f} %", "0",
         tc.n_outside == 0),
    ]
    peak_rows = [(f"{s.label} ({s.equation})", f"{c.worst[s.name].value:.4f} at "
                  f"{c.worst[s.name].w:.3g} rad/s (ZOH {z.worst[s.name].value:.4f})",
                  f"<= {s.limit}", max(c.worst[s.name].value, z.worst[s.name].value) <= s.limit)
                 for s in sp.by_kind("peak", specs)]
    return rows[:2] + peak_rows + rows[2:]


def meets_specs(a: Assessment, limits: TrackingLimits) -> bool:
    """Whether a pair passes every row of ``spec_checks``.

    Parameters
    ----------
    a : Assessment
        The verified pair.
    limits : TrackingLimits
        Accepted tracking misses [dB].

    Returns
    -------
    bool
    """
    return all(ok for *_, ok in spec_checks(a, limits))


def nonlinear_steps(G, F, K_i=(0.0, 2.4e-11), T: float = 20.0, step: float = 0.1,
                    Ts: float = TS, tol: float = 1e-3) -> list[dict]:
    """100 mm steps on the nonlinear plant (``controllers.closed_loop``).

    Nominal plant (docs/model.md: 300 kg against 130 kN/m), at each leakage level.

    Parameters
    ----------
    G, F : CornerTF
        Controller [V/m] and prefilter.
    K_i : sequence of float
        Leakage levels [m3/(s Pa)].
    T : float
        Duration [s].
    step : float
        Reference step [m].
    Ts : float
        Sample time [s].
    tol : float
        Distance outside the envelope still counted inside [m].

    Returns
    -------
    list of dict
        Per K_i: final_error_m [m], max_outside_envelope_m [m], inside_at_1mm,
        max_leak_lpm [L/min], cavitation.
    """
    from .closed_loop import simulate

    env = verify_time(nominal(), G, F, t_end=T, dt=Ts).envelope
    out = []
    for k in K_i:
        r = simulate(T=T, Ts=Ts, r=step, K_i=k, G=G, F=F)
        x = np.asarray(r.x_p)
        n = min(x.size, env[0].size)
        exc = np.maximum(x[:n] - step * env[1][:n], step * env[0][:n] - x[:n])
        out.append({"K_i": k, "final_error_m": float(step - x[-1]),
                    "max_outside_envelope_m": float(exc.max()),
                    "inside_at_1mm": bool(exc.max() <= tol),
                    "max_leak_lpm": float(np.max(np.abs(r.Q_l_lpm))),
                    "cavitation": bool(r.cavitation)})
    return out


def design(levels: int = 3, out=DEFAULT_OUT, ladder=LADDER, quiet: bool = True) -> dict:
    """Loop-shape G and F, verify them against G_FTC/F_FTC, write the results.

    Parameters
    ----------
    levels : int
        Grid levels per Table 1 parameter of the verification set.
    out : path-like
        Folder of ``loopshape.json`` and ``loopshape.md`` (created).
    ladder : sequence of dict
        Margin settings (per spec name, and "pole_max" [1/s]) tried in order, least
        conservative first; the first whose pair meets every spec is kept.
    quiet : bool
        No progress bar (it is drawn only on a terminal anyway).

    Returns
    -------
    dict
        The result (as written to ``loopshape.json``).
    """
    t0 = time.perf_counter()
    # weights: reference assessment 3, per rung shaping G 3, F 1, assessment 3; nonlinear 2
    bar = progress_bar(3 + 7 * len(ladder) + 2, quiet, "reference G_FTC, F_FTC")
    try:
        result = _design(levels, Path(out), ladder, bar, t0)
    finally:
        bar.close()
    return result


def _design(levels, out, ladder, bar, t0) -> dict:
    pset = design_set("FTC", levels)
    steps = vertices((0.0, 2.4e-11))
    ref = assess(designs.G_FTC, designs.F_FTC, pset, steps, "G_FTC, F_FTC")
    bar.update(3)
    limits = ref.misses()
    tried, chosen = [], None
    for k, rung in enumerate(ladder):
        rung = dict(rung)
        pmax = rung.pop("pole_max")
        bar.set_description(f"margins {k + 1}/{len(ladder)}: shaping G")
        G = shape_controller_on_set(steps, margins=rung, pole_max=pmax)
        bar.update(3)
        bar.set_description(f"margins {k + 1}/{len(ladder)}: shaping F")
        F, gamma = shape_prefilter(G, pset, steps, limits)
        G, F = _round(G), _round(F)
        bar.update(1)
        bar.set_description(f"margins {k + 1}/{len(ladder)}: verifying")
        a = assess(G, F, pset, steps, "loop-shaped G, F")
        bar.update(3)
        ok = meets_specs(a, limits)
        tried.append({"margins": {**rung, "pole_max": pmax}, "G": _corners(G), "F": _corners(F),
                      "hf_gain_db_at_100": hf_gain_db(G), "step_excess_est": gamma,
                      "step_excess": a.steps.worst.value, "meets_specs": ok,
                      "failed": [r[0] for r in spec_checks(a, limits) if not r[3]]})
        if ok:
            chosen = a
            bar.update(7 * (len(ladder) - k - 1))
            break
    out.mkdir(parents=True, exist_ok=True)
    if chosen is None:  # keep what was tried
        (out / "loopshape_failed.json").write_text(json.dumps(tried, indent=2))
        raise RuntimeError("no margin setting of the ladder gave a pair meeting every spec")
    a = chosen
    G, F = a.G, a.F
    bar.set_description("nonlinear plant")
    nl = nonlinear_steps(G, F)
    nl_ref = nonlinear_steps(designs.G_FTC, designs.F_FTC)
    result = {
        "G": _corners(G), "F": _corners(F), "margins_used": tried[-1]["margins"],
        "ladder": tried,
        "gain": gain_figures(G), "gain_G_FTC": gain_figures(designs.G_FTC),
        "margins": margins(G), "margins_G_FTC": margins(designs.G_FTC),
        "limits": vars(limits), "specs": [list(r) for r in spec_checks(a, limits)],
        "specs_G_FTC": [list(r) for r in spec_checks(ref, limits)],
        "nonlinear": nl, "nonlinear_G_FTC": nl_ref,
        "reproduces_G_LS_F_LS": bool(G == G_LS and F == F_LS),
        "seconds": time.perf_counter() - t0,
    }
    (out / "loopshape.json").write_text(json.dumps(result, indent=2))
    (out / "loopshape.md").write_text(report(result, ref, a))
    bar.update(2)
    return result


def _corners(c: CornerTF) -> dict:
    return {"gain": c.gain, "zeros": list(c.zeros), "poles": list(c.poles), "n_int": c.n_int}


def _fmt(c: CornerTF, var="s") -> str:
    z = "".join(f"({var}/{v:.4g} + 1)" for v in c.zeros) or "1"
    p = "".join(f"({var}/{v:.4g} + 1)" for v in c.poles)
    den = ("s " if c.n_int else "") + p
    return f"{c.gain:.4g} {z} / ({den.strip()})" if c.gain != 1.0 else f"{z} / ({den.strip()})"


def report(res: dict, ref: Assessment, a: Assessment) -> str:
    """Markdown report comparing G_FTC/F_FTC with the loop-shaped pair.

    Parameters
    ----------
    res : dict
        The result of ``design``.
    ref : Assessment
        G_FTC/F_FTC's assessment.
    a : Assessment
        The loop-shaped pair's.

    Returns
    -------
    str
        The report (Markdown).
    """
    g, g0 = res["gain"], res["gain_G_FTC"]
    m, m0 = res["margins"], res["margins_G_FTC"]
    lines = ["# Automatic QFT loop shaping", "",
             f"- G_LS = {_fmt(a.G)}", f"- F_LS = {_fmt(a.F)}",
             f"- G_FTC = {_fmt(ref.G)}, F_FTC = {_fmt(ref.F)} (Eqs 29, 32)", "",
             "Specs over the 3-level leaky Table 1 grid (87 480 plants, all quadrants, 5 K_i "
             f"levels), continuous and ZOH at Ts = {TS * 1e3:g} ms; steps over the leaky vertex "
             f"set (1536 plants, K_i 0 and 2.4e-11). Tracking misses may not exceed those of "
             f"G_FTC/F_FTC (+{TRACK_TOL_DB} dB numerical tolerance); Eq 30 tolerance "
             f"{EQ30_TOL_DB} dB.", "",
             "| spec | limit | G_FTC, F_FTC | met | G_LS, F_LS | met |", "|---|---|---|---|---|---|"]
    for r0, r1 in zip(res["specs_G_FTC"], res["specs"]):
        lines.append(f"| {r1[0]} | {r1[2]} | {r0[1]} | {'yes' if r0[3] else 'NO'} | {r1[1]} | "
                     f"{'yes' if r1[3] else 'NO'} |")
    rows = [("dB abs G at 10 rad/s", "db_at_10"), ("dB abs G at 100 rad/s", "db_at_100"),
            ("max dB abs G above 10 rad/s", "max_db_above_10")]
    for name, k in rows:
        lines.append(f"| {name} | - | {g0[k]:.2f} | | {g[k]:.2f} ({g[k] - g0[k]:+.2f}) | |")
    for name, k, f in (("gain margin, nominal loop [dB]", "gain_margin_db", "{:.1f}"),
                       ("phase margin [deg]", "phase_margin_deg", "{:.1f}"),
                       ("gain crossover [rad/s]", "w_gain_crossover", "{:.3g}"),
                       ("phase crossover [rad/s]", "w_phase_crossover", "{:.3g}")):
        lines.append(f"| {name} | - | {f.format(m0[k])} | | {f.format(m[k])} | |")
    lines += ["", "## Nonlinear plant (controllers.closed_loop, 100 mm step, 300 kg, 130 kN/m, "
              f"Ts = {TS * 1e3:g} ms)", "",
              "| design | K_i | final error [mm] | max outside envelope [mm] | inside at 1 mm | "
              "max leakage [L/min] |", "|---|---|---|---|---|---|"]
    for name, key in (("G_FTC, F_FTC", "nonlinear_G_FTC"), ("G_LS, F_LS", "nonlinear")):
        for r in res[key]:
            lines.append(f"| {name} | {r['K_i']:g} | {1e3 * r['final_error_m']:.3f} | "
                         f"{1e3 * r['max_outside_envelope_m']:.3f} | "
                         f"{'yes' if r['inside_at_1mm'] else 'NO'} | {r['max_leak_lpm']:.2f} |")
    keys = list(res["ladder"][0]["margins"])
    lines += ["", "## Margin ladder tried", "",
              "| " + " | ".join(f"margin {k}" if k != "pole_max" else "slowest pole [1/s]"
                               for k in keys) + " | dB abs G(j100) | "
              "step excess (est./exact) | meets specs |", "|---" * (len(keys) + 3) + "|"]
    for t in res["ladder"]:
        lines.append("| " + " | ".join(f"{t['margins'][k]:g}" for k in keys) +
                     f" | {t['hf_gain_db_at_100']:.2f} | "
                     f"{100 * t['step_excess_est']:.2f} % / {100 * t['step_excess']:.2f} % | "
                     f"{'yes' if t['meets_specs'] else 'no'} |")
    lines += ["", "## Verification (controllers.verify)", "",
              table([ref.cont, ref.zoh, a.cont, a.zoh]), "",
              f"Run time {res['seconds']:.0f} s.", ""]
    return "\n".join(lines)


EPILOG = """examples:
  python -m controllers.loopshape                      writes build/qft_LS/loopshape.{md,json}
  python -m controllers.loopshape --out /tmp/ls --quiet

Takes several minutes (a progress bar with an ETA is shown on a terminal). The
delivered result is controllers.designs.G_LS/F_LS; verify it with
python -m controllers.verify --design LS."""


def main(argv=None) -> int:
    """Command line of ``python -m controllers.loopshape`` (see ``--help``).

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status: 0 done, 2 failed.
    """
    ap = CommandParser(prog="python -m controllers.loopshape",
                                 description="Automatic QFT loop shaping of a fault-tolerant G "
                                             "and its prefilter F, verified against G_FTC.",
                                 epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(DEFAULT_OUT), metavar="DIR",
                    help=f"output folder (default {DEFAULT_OUT})")
    ap.add_argument("--quiet", action="store_true",
                    help="no progress bar and no report on stdout (only the final line)")
    a = ap.parse_args(argv)
    try:
        t0 = time.perf_counter()
        design(out=a.out, quiet=a.quiet)
    except (ValueError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not a.quiet:
        print((Path(a.out) / "loopshape.md").read_text())
    print(f"wrote {a.out}/loopshape.md and loopshape.json in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
