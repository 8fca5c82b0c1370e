"""Automatic QFT loop shaping (issue 5 item 7): a fault-tolerant controller of G_FTC's
structure with less high-frequency gain, and its prefilter.

Controller structure (as Eq 29):  G = K (s/z1 + 1)(s/z2 + 1) / (s (s/p1 + 1)(s/p2 + 1)).

1. Bounds of the leaky 3-level Table 1 set (``controllers.bounds``) at ``W_SHAPE``.
2. Minimize dB|G(j W_HF)| over log10(K, z1, z2, p1, p2) with scipy's COBYLA from
   G_FTC. ``shape_controller`` (method 'bounds', the QFT way): L0 = G P0 outside
   every bound by ``margin_db`` at each design frequency and the nominal loop
   stable. The bounds at discrete frequencies are conservative (hull of the
   union, nearest grid phases), and G_FTC itself touches them at 1 rad/s, so this
   finds little. ``shape_controller_on_set`` (method 'set', default): the specs
   evaluated directly on the leaky vertex set (1536 plants) in the loop; the
   bound margins of the result are reported.
3. ``shape_prefilter``: F of Eq 32's structure (3 zeros, 3 poles, unit DC gain)
   fitted by Nelder-Mead so that |F| T of every member lies in [|T_L|, |T_U|]
   below 120 rad/s as far as possible (minimax of the dB violation).
4. Both verified over the whole set with ``controllers.verify``.

``python -m controllers.loopshape [--out DIR]`` runs it and writes ``loopshape.json``
(the controller and prefilter corners, read back by ``verify --design LS``).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy import optimize

from . import batchlti as bl
from . import bounds as bd
from . import designs
from . import templates as tp
from .designs import CornerTF
from .uncertainty import design_set, nominal

#: Design frequencies of the loop shaping [rad/s] (denser than the report's).
W_SHAPE = np.array([0.05, 0.1, 0.2, 0.5, 1.0, 1.5, 2.0, 3.0, 5.0, 7.0, 10.0, 15.0, 20.0,
                    30.0, 50.0, 85.0, 150.0])
#: Frequency [rad/s] at which the high-frequency gain is minimized.
W_HF = 100.0
DEFAULT_OUT = Path("build/qft_LS")


def controller(x) -> CornerTF:
    """G of the Eq 29 structure from x = log10(K, z1, z2, p1, p2)."""
    K, z1, z2, p1, p2 = 10 ** np.asarray(x, float)
    return CornerTF(float(K), (float(z1), float(z2)), (float(p1), float(p2)), n_int=1)


def _x_of(G: CornerTF):
    return np.log10([G.gain, *G.zeros, *G.poles])


def hf_gain_db(G, w=W_HF) -> float:
    return float(20 * np.log10(abs(G(1j * w))))


def shape_controller(b: bd.Bounds, nom: tp.Templates, x0=None, margin_db: float = 0.5,
                     maxiter: int = 3000) -> CornerTF:
    """COBYLA minimization of the high-frequency gain subject to the bounds."""
    x0 = _x_of(designs.G_FTC) if x0 is None else np.asarray(x0, float)
    num_P, den_P = nominal().coefficients()

    def cons(x):
        G = controller(x)
        ph, mg = tp.nichols(G.num(), G.den(), b.w)
        c = [b.worst_margin(j, nom.phase[0, j] + ph[j], nom.mag[0, j] + mg[j]) - margin_db
             for j in range(b.w.size)]
        char = bl.polyadd_rows(bl.polymul_rows(den_P, np.array(G.den())),
                               bl.polymul_rows(num_P, np.array(G.num())))
        c.append(-0.3 - np.nanmax(bl.roots_rows(char).real))
        c = np.minimum(np.array(c, float), 50.0)
        # corners ordered and within 0.01..1000 rad/s
        c = np.r_[c, x[2] - x[1], x[4] - x[3], x[1:] + 2.0, 3.0 - x[1:]]
        return c

    res = optimize.minimize(lambda x: hf_gain_db(controller(x)), x0, method="COBYLA",
                            constraints=[{"type": "ineq", "fun": cons}],
                            options={"maxiter": maxiter, "rhobeg": 0.1, "tol": 1e-4})
    G = controller(res.x)
    if np.min(cons(res.x)) < -1e-3:
        raise RuntimeError(f"loop shaping found no feasible controller: {res.message}")
    return G


def shape_controller_on_set(pset, x0=None, margin: float = 0.02, w=None,
                            maxiter: int = 3000) -> CornerTF:
    """COBYLA minimization of the high-frequency gain with the specs checked directly
    on ``pset`` (e.g. the leaky vertex set): max|T| <= 1.6 - margin, max|S| <= 1.8 -
    margin, Eq 30 spread met below 30 rad/s, every loop stable with
    its slowest pole left of -0.3 1/s."""
    from .verify import Loop

    x0 = _x_of(designs.G_FTC) if x0 is None else np.asarray(x0, float)
    w = np.logspace(-2, np.log10(300.0), 160) if w is None else np.asarray(w, float)
    wt = w[w <= 30.0]
    delta = 20 * np.log10(np.abs(designs.T_U(1j * wt) / designs.T_L(1j * wt)))

    def cons(x):
        G = controller(x)
        loop = Loop(pset, G, designs.F_FTC)
        L, _ = loop.responses(slice(None), w)
        T = np.abs(L / (1 + L))
        S = np.abs(1 / (1 + L))
        dT = 20 * np.log10(T[:, w <= 30.0])
        spread = (dT.max(axis=0) - dT.min(axis=0)) - delta
        pole = np.nanmax(loop.poles().real)
        c = [designs.STABILITY_SPEC - margin - T.max(), designs.SENSITIVITY_SPEC - margin - S.max(),
             -spread.max(), -0.3 - pole]
        return np.r_[np.minimum(c, 50.0), x[2] - x[1], x[4] - x[3], x[1:] + 2.0, 3.0 - x[1:]]

    res = optimize.minimize(lambda x: hf_gain_db(controller(x)), x0, method="COBYLA",
                            constraints=[{"type": "ineq", "fun": cons}],
                            options={"maxiter": maxiter, "rhobeg": 0.1, "tol": 1e-4})
    if np.min(cons(res.x)) < -1e-3:
        raise RuntimeError(f"loop shaping found no feasible controller: {res.message}")
    return controller(res.x)


def shape_prefilter(w, T_min_db, T_max_db, x0=None, w_max: float = 120.0,
                    inset_db: float = 0.05) -> CornerTF:
    """F with unit DC gain fitting dB|F| into [T_L - T_min, T_U - T_max] (shrunk by
    ``inset_db`` each side) below w_max (the hydraulic resonance included)."""
    sel = w <= w_max
    w = w[sel]
    lo = 20 * np.log10(np.abs(designs.T_L(1j * w))) - T_min_db[sel] + inset_db
    hi = 20 * np.log10(np.abs(designs.T_U(1j * w))) - T_max_db[sel] - inset_db
    x0 = np.log10([*designs.F_FTC.zeros, *designs.F_FTC.poles]) if x0 is None else x0

    def filt(x):
        c = 10 ** np.asarray(x)
        return CornerTF(1.0, tuple(map(float, c[:3])), tuple(map(float, c[3:])))

    def cost(x):
        f = 20 * np.log10(np.abs(filt(x)(1j * w)))
        viol = np.maximum(lo - f, f - hi)
        return float(np.max(viol) + 1e-3 * np.mean(np.maximum(viol, -3.0)))

    res = optimize.minimize(cost, x0, method="Nelder-Mead",
                            options={"maxiter": 4000, "xatol": 1e-5, "fatol": 1e-6})
    return filt(res.x)


def margins(G) -> dict:
    """Gain and phase margins of the nominal loop G P0 (python-control)."""
    import control

    from .verify import as_tf

    num_P, den_P = nominal().coefficients()
    L = control.tf(np.trim_zeros(num_P[0], "f"), np.trim_zeros(den_P[0], "f")) * \
        control.tf(*as_tf(G))
    gm, pm, wcg, wcp = control.margin(L)
    return {"gain_margin_db": float(20 * np.log10(gm)) if np.isfinite(gm) else float("inf"),
            "phase_margin_deg": float(pm), "w_phase_crossover": float(wcg),
            "w_gain_crossover": float(wcp)}


def design(levels: int = 3, margin_db: float = 0.5, out=DEFAULT_OUT, method: str = "set") -> dict:
    """Run steps 1-4; write ``loopshape.json`` under ``out``; return the result dict."""
    from .verify import verify_frequency, verify_time
    from .uncertainty import vertices

    t0 = time.perf_counter()
    pset = design_set("FTC", levels)
    tmpl = tp.compute(pset, W_SHAPE)
    nom = tp.compute(nominal(), W_SHAPE)
    b = bd.compute(tmpl, nom)
    if method == "bounds":
        G = shape_controller(b, nom, margin_db=margin_db)
    else:
        G = shape_controller_on_set(vertices((0.0, 2.4e-11)))
    ph, mg = tp.nichols(G.num(), G.den(), b.w)
    bound_margins = [b.worst_margin(j, nom.phase[0, j] + ph[j], nom.mag[0, j] + mg[j])
                     for j in range(b.w.size)]
    r = verify_frequency(pset, G, designs.F_FTC)
    F = shape_prefilter(r.w, r.curves["T_min"], r.curves["T_max"])
    r = verify_frequency(pset, G, F, label="loop-shaped")
    tc = verify_time(vertices((0.0, 2.4e-11)), G, F)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    result = {
        "method": method,
        "worst_bound_margin_db": {f"{wj:g}": m for wj, m in zip(b.w, bound_margins)},
        "G": {"gain": G.gain, "zeros": list(G.zeros), "poles": list(G.poles), "n_int": 1},
        "F": {"gain": F.gain, "zeros": list(F.zeros), "poles": list(F.poles), "n_int": 0},
        "hf_gain_db_at_100": hf_gain_db(G),
        "hf_gain_db_at_100_G_FTC": hf_gain_db(designs.G_FTC),
        "hf_gain_db_at_100_G_N": hf_gain_db(designs.G_N),
        "margins": margins(G), "margins_G_FTC": margins(designs.G_FTC),
        "verification": {
            "plants": r.n, "stable": r.stable, "max_T": r.T.value, "max_S": r.S.value,
            "below_TL_db": [(b_.lo, b_.hi, b_.worst.value) for b_ in r.bands["below_TL"]],
            "above_TU_db": [(b_.lo, b_.hi, b_.worst.value) for b_ in r.bands["above_TU"]],
            "spread_excess_db": r.spread.value,
            "steps_outside_envelope": tc.n_outside, "steps_worst_excess": tc.worst.value,
        },
        "seconds": time.perf_counter() - t0,
    }
    (out / "loopshape.json").write_text(json.dumps(result, indent=2))
    return result


def load_result(path=DEFAULT_OUT / "loopshape.json"):
    """(G, F) CornerTFs from a ``loopshape.json``."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: run python -m controllers.loopshape first")
    d = json.loads(path.read_text())
    mk = lambda c: CornerTF(c["gain"], tuple(c["zeros"]), tuple(c["poles"]), c["n_int"])  # noqa: E731
    return mk(d["G"]), mk(d["F"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m controllers.loopshape",
                                 description="Automatic QFT loop shaping of a fault-tolerant G.")
    ap.add_argument("--out", default=str(DEFAULT_OUT))
    ap.add_argument("--margin", type=float, default=0.5, help="bound margin [dB]")
    ap.add_argument("--method", default="set", choices=("set", "bounds"),
                    help="constraints: specs on the leaky vertex set, or the QFT bounds")
    a = ap.parse_args(argv)
    try:
        res = design(margin_db=a.margin, out=a.out, method=a.method)
    except (ValueError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
