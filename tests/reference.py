"""A scipy reference of the nonlinear plant for accuracy tests.

Integrates ``model.plant.derivatives`` with ``solve_ivp`` (DOP853, tight
tolerances) between sample instants, with the inputs held, and locates every mode
change (V2 side leaving its hysteresis band, and for the ``ratio`` law the sign
of v_p) as a terminal event. No cavitation clamping: use it where none occurs.
"""
from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from model.plant import SIDE_B, derivatives, equilibrium, switch_threshold

ATOL = np.array([1e-13, 1e-13, 1e-5, 1e-5, 1e-10])


def sampled_loop(p, n, Ts, control, K_i=lambda t: 0.0, F_ext=0.0, rtol=1e-11, events=None):
    """Run n sample intervals of Ts [s].

    ``control(i, x_p) -> u`` is called at each sample t = i Ts with the measured
    position and returns the voltage held over the interval. Returns x_p at
    t = 0, Ts, ..., n Ts (array of n + 1). ``events``, a list, receives (t, kind) of
    every mode change located, kind "side" or "direction".
    """
    x0, v0, pa, pb, w, side = equilibrium(p, K_i=K_i(0.0), F_ext=F_ext)
    y = np.array([x0, v0, pa, pb, w])
    extending = True
    out = np.empty(n + 1)
    out[0] = y[0]
    for i in range(n):
        u = control(i, y[0])
        u_sat = min(max(u, -p.u_max), p.u_max)
        Ki = K_i(i * Ts)
        t0, t1 = i * Ts, (i + 1) * Ts
        while True:
            thr = switch_threshold(p, side)

            def ev_p(t, z, thr=thr):
                return z[2] - p.alpha * z[3] - thr

            ev_p.terminal = True
            ev_p.direction = -1 if side == SIDE_B else 1
            watch = [ev_p]
            if p.makeup == "ratio":
                def ev_v(t, z):
                    return z[1]

                ev_v.terminal = True
                ev_v.direction = -1 if extending else 1
                watch.append(ev_v)
            sol = solve_ivp(
                lambda t, z, u_sat=u_sat, Ki=Ki, side=side, extending=extending: derivatives(
                    p, *z, u_sat, Ki, F_ext, side, extending),
                (t0, t1), y, method="DOP853", rtol=rtol, atol=ATOL, events=watch,
            )
            y = sol.y[:, -1]
            if sol.status != 1:
                break
            if sol.t_events[0].size:
                side = 1 - side
                if events is not None:
                    events.append((float(sol.t_events[0][0]), "side"))
            if len(watch) > 1 and sol.t_events[1].size:
                extending = not extending
                if events is not None:
                    events.append((float(sol.t_events[1][0]), "direction"))
            t0 = sol.t[-1]
        out[i + 1] = y[0]
    return out
