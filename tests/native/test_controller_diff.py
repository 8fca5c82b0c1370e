"""Differential test: the C controller of the native controller FMUs against
``controllers.discrete.TwoDofController``.

Designs: the two built-in ones, a PI (biproper with an integrator: the direct-term
path), a double integrator, one without integrators, and a discrete design (Ts
pinned). Continuous designs also at two other sample times (the C code does the
Tustin map at the parameter Ts). Signals saturate the output and reverse;
communication steps are uniform or random (so samples fall inside steps). Required:
u, r_f and e agree to 1e-12 relative to each signal's largest magnitude.
"""
from __future__ import annotations

import random

import pytest

from controllers.discrete import TwoDofController
from fmu_build import native
from fmu_build.builtin import design_config

from .host import ERROR, OK, Native, unpack

RTOL = 1e-12


def _cfg(G, F, Ts=1e-3, u_max=10.0, discrete=False):
    return {"G": {"num": G[0], "den": G[1], "discrete": discrete},
            "F": {"num": F[0], "den": F[1], "discrete": discrete},
            "Ts": Ts, "u_max": u_max, "Ts_fixed": discrete,
            "units": {"r": "m", "y": "m", "u": "V"}, "description": "test design"}


DESIGNS = {
    "QFT_N": design_config("QFT_N"),
    "QFT_FTC": design_config("QFT_FTC"),
    "T_PI": _cfg(([40.0, 200.0], [1.0, 0.0]), ([1.0], [0.2, 1.0]), u_max=5.0),
    "T_DOUBLE_INT": _cfg(([10.0, 10.0], [0.01, 1.0, 0.0, 0.0]), ([1.0], [0.5, 1.0])),
    "T_NO_INT": _cfg(([50.0], [0.05, 1.0]), ([1.0], [1.0])),
    "T_DISCRETE": _cfg(([0.5, -0.49], [1.0, -1.0]), ([0.1], [1.0, -0.9]), discrete=True),
}


@pytest.fixture(scope="module")
def controller_fmus(tmp_path_factory):
    root = tmp_path_factory.mktemp("ctrl_native")
    out = {}
    for name, cfg in DESIGNS.items():
        fmu = native.build(name, "controller", root / "fmus", cfg, windows=False)
        out[name] = unpack(fmu, root / name)
    return out


def _signals(seed, n):
    rng = random.Random(seed)
    r = y = 0.0
    out = []
    for k in range(n):
        if k % 700 == 0:
            r = rng.choice([-1, 1]) * rng.uniform(0.05, 0.6)
        y += 0.002 * (r - y) + rng.uniform(-1e-3, 1e-3)
        out.append((r, y))
    return out


def _steps(seed, n, variable):
    rng = random.Random(seed + 1000)
    return [rng.uniform(0.3e-3, 2.1e-3) if variable else 1e-3 for _ in range(n)]


def _reference(cfg, Ts):
    G = (cfg["G"]["num"], cfg["G"]["den"])
    F = (cfg["F"]["num"], cfg["F"]["den"])
    return TwoDofController(G, F, Ts, u_max=cfg["u_max"], discrete=cfg["Ts_fixed"])


def _compare(folder, cfg, Ts, seed, variable, r_init=0.0, u_init=0.0):
    ref = _reference(cfg, Ts)
    if r_init != 0.0 or u_init != 0.0:  # as the pythonfmu slave does
        ref.preset(r_init, u_init)
    fmu = Native(folder)
    try:
        assert fmu.init(Ts=Ts, r_init=r_init, u_init=u_init) == OK, fmu.log
        assert fmu.get("u", "r_f", "e") == [ref.u, ref.r_f, ref.e]
        n = 3000
        sig, steps = _signals(seed, n), _steps(seed, n, variable)
        got, exp = [], []
        t = 0.0
        for (r, y), h in zip(sig, steps):
            assert fmu.set(r=r, y=y) == OK
            assert fmu.step(t, h) == OK, fmu.log
            got.append(fmu.get("u", "r_f", "e"))
            ref.advance(t, h, r, y)
            exp.append((ref.u, ref.r_f, ref.e))
            t = t + h
    finally:
        fmu.free()
    saturated = sum(abs(e[0]) >= cfg["u_max"] for e in exp)
    for i, label in enumerate(("u", "r_f", "e")):
        scale = max(abs(e[i]) for e in exp)
        dev = max(abs(g[i] - e[i]) for g, e in zip(got, exp))
        assert dev <= RTOL * scale, f"{label}: max deviation {dev:.3g} of max |{label}| {scale:.3g}"
    return saturated


@pytest.mark.parametrize("name", list(DESIGNS))
@pytest.mark.parametrize("variable", [False, True], ids=["uniform", "variable"])
def test_c_controller_matches_python(controller_fmus, name, variable):
    cfg = DESIGNS[name]
    sample_times = [cfg["Ts"]] if cfg["Ts_fixed"] else [cfg["Ts"], 2.5e-4, 5e-3]
    saturated = 0
    for i, Ts in enumerate(sample_times):
        seed = 10 * list(DESIGNS).index(name) + i
        saturated += _compare(controller_fmus[name], cfg, Ts, seed=seed, variable=variable)
    if name in ("QFT_N", "QFT_FTC", "T_PI"):
        assert saturated > 0, "the signals should drive the output into saturation"


@pytest.mark.parametrize("name", list(DESIGNS))
def test_c_preset_matches_python(controller_fmus, name):
    """r_init/u_init: the C port of TwoDofController.preset gives the same steady state
    (and the same trajectory after it); where Python refuses, exitInitialization does."""
    cfg = DESIGNS[name]
    for r0, u0 in ((0.05, 2.0), (-0.1, -9.5), (0.02, 0.0), (0.0, 11.0), (0.03, 1e-3)):
        try:
            ref = _reference(cfg, cfg["Ts"])
            ref.preset(r0, u0)
            python_ok = True
        except ValueError:
            python_ok = False
        if python_ok:
            _compare(controller_fmus[name], cfg, cfg["Ts"], seed=5, variable=False, r_init=r0, u_init=u0)
            continue
        fmu = Native(controller_fmus[name])
        try:
            assert fmu.setup() == OK and fmu("EnterInitializationMode") == OK
            assert fmu.set(r_init=r0, u_init=u0) == OK
            assert fmu("ExitInitializationMode") == ERROR, (name, r0, u0)
            assert "r_init" in fmu.messages(ERROR)[-1]
        finally:
            fmu.free()
