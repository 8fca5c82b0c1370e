"""The sampled-data loop u = G (F r - y), y = x_p, run directly on ``model.plant``.

No FMI: the monolithic reference that the FMU co-simulation is compared against
and the quick way to try a design on the nonlinear plant. Standard library only.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from model.params import NOMINAL, EHAParams
from model.plant import EHAPlant

from .designs import CornerTF, design
from .discrete import TwoDofController

__all__ = ["LoopResult", "controller_for", "simulate"]


@dataclass
class LoopResult:
    """Samples at t = 0, Ts, 2 Ts, ...: lists of equal length.

    Parameters
    ----------
    t : list of float
        Times [s].
    r : list of float
        Reference [m].
    x_p : list of float
        Piston position [m].
    u : list of float
        Controller output [V], held over the following interval.
    Q_l_lpm : list of float
        Leakage flow [L/min].
    quadrant : list of int
        Article quadrant 1-4.
    cavitation : bool
        True if any sub-step clamped a pressure.
    """

    t: list = field(default_factory=list)
    r: list = field(default_factory=list)
    x_p: list = field(default_factory=list)
    u: list = field(default_factory=list)
    Q_l_lpm: list = field(default_factory=list)
    quadrant: list = field(default_factory=list)
    cavitation: bool = False


def controller_for(name: str, Ts: float = 1e-3, u_max: float = NOMINAL.u_max,
                   G: CornerTF | None = None, F: CornerTF | None = None) -> TwoDofController:
    """The discrete controller of a design of ``controllers.designs.REGISTRY``.

    Parameters
    ----------
    name : str
        Design name ('N', 'FTC', 'LS'; case-insensitive).
    Ts : float
        Sample time [s].
    u_max : float
        Output saturation [V].
    G, F : CornerTF, optional
        Replace the design's controller [V/m] / prefilter.

    Returns
    -------
    TwoDofController
        Tustin discretization of u = sat(G (F r - y)).
    """
    d = design(name)
    G0, F0 = d.G, d.F
    G, F = (G0 if G is None else G), (F0 if F is None else F)
    return TwoDofController((G.num(), G.den()), (F.num(), F.den()), Ts, u_max)


def simulate(name: str = "FTC", params: EHAParams = NOMINAL, T: float = 20.0,
             Ts: float = 1e-3, r: Callable[[float], float] | float = 0.1,
             K_i: Callable[[float], float] | float = 0.0, G: CornerTF | None = None,
             F: CornerTF | None = None) -> LoopResult:
    """Run the sampled loop on the nonlinear plant.

    ``r`` and ``K_i`` are sampled at each t = n Ts and held over the interval (as a
    co-simulation master does).

    Parameters
    ----------
    name : str
        Design name (see ``controller_for``).
    params : EHAParams
        Plant parameters (SI).
    T : float
        Duration [s].
    Ts : float
        Sample time [s].
    r : float or callable
        Reference position [m], constant or a function of time [s].
    K_i : float or callable
        Leakage coefficient [m3/(s Pa)], constant or a function of time [s].
    G, F : CornerTF, optional
        Replace the design's controller / prefilter.

    Returns
    -------
    LoopResult
    """
    ctrl = controller_for(name, Ts, params.u_max, G, F)
    r_of = r if callable(r) else (lambda t, v=float(r): v)
    k_of = K_i if callable(K_i) else (lambda t, v=float(K_i): v)
    plant = EHAPlant(params, K_i=k_of(0.0))
    out = LoopResult()
    n = int(round(T / Ts))
    for i in range(n + 1):
        t = i * Ts
        ri = r_of(t)
        out.t.append(t)
        out.r.append(ri)
        out.x_p.append(plant.x_p)
        out.Q_l_lpm.append(plant.Q_l_lpm)
        out.quadrant.append(plant.quadrant)
        if i == n:
            out.u.append(ctrl.u)
            break
        u = ctrl.sample(ri, plant.x_p)
        out.u.append(u)
        plant.set_inputs(u=u, K_i=k_of(t))
        plant.advance(Ts)
        out.cavitation |= plant.cavitation
    return out
