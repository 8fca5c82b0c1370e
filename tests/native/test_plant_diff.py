"""Differential test: the C plant of the native EHA.fmu against model/plant.py.

The C plant is a hand port of the Python plant, so this test is what holds the two
together: 200 seeded random cases over the Table 1 box and the extra parameters,
both makeup laws, V2 hysteresis from 0 (ideal sign logic) up, leakage ramps up to
2.4e-11, voltages through saturation and sign changes, steps of F_ext, 5 s each at
1 ms communication steps, through the FMU's C API. Required: x_p, the pressures, the
quadrant and the cavitation flag equal to the bit at every step (the C port does the
Python plant's floating-point operations in the same order), and the cases must
exercise what they claim: both makeup laws, saturation, three or more quadrants and
cavitation (82 of the 200 cases cavitate).
"""
from __future__ import annotations

import ctypes as C
import math
import random

import pytest

from model.params import MAKEUP_LAWS, NOMINAL, RANGES, EHAParams
from model.plant import EHAPlant

from .host import OK, Native

N_CASES = 200
T_END = 5.0
DT = 1e-3


def random_case(seed: int) -> dict:
    """Parameters and input signals of one case."""
    rng = random.Random(seed)
    p = {name: rng.uniform(lo, hi) for name, (lo, hi) in RANGES.items() if name != "K_i"}
    for name in ("V_d", "A_a", "alpha", "K_m"):
        p[name] = getattr(NOMINAL, name) * rng.uniform(0.9, 1.1)
    p["p_c"] = rng.uniform(3e5, 8e5)
    p["u_max"] = rng.uniform(5.0, 12.0)
    p["p_hys"] = 0.0 if rng.random() < 0.25 else rng.uniform(0.0, 2e4)
    p["x_p0"] = rng.uniform(-0.05, 0.05)
    p["makeup"] = MAKEUP_LAWS[seed % 2]
    h_max = 0.0 if rng.random() < 0.8 else rng.uniform(5e-5, 5e-4)
    sig = dict(
        amp=rng.uniform(0.5, 15.0), freq=rng.uniform(0.2, 3.0), phase=rng.uniform(0, 2 * math.pi),
        offset=rng.uniform(-3.0, 3.0), u_step_t=rng.uniform(0, T_END), u_step=rng.uniform(-8, 8),
        K_end=rng.uniform(0.0, 2.4e-11), K_t0=rng.uniform(0, 2.0), K_t1=rng.uniform(2.0, T_END),
        F0=rng.uniform(-3e3, 3e3) if rng.random() < 0.5 else 0.0, F_t=rng.uniform(0, T_END),
        F1=rng.uniform(-5e3, 5e3),
    )
    return {"params": p, "h_max": h_max, "sig": sig}


def inputs_at(sig: dict, t: float) -> tuple[float, float, float]:
    """(u [V], K_i [m3/(s.Pa)], F_ext [N]) held over the step starting at t."""
    u = sig["offset"] + sig["amp"] * math.sin(2 * math.pi * sig["freq"] * t + sig["phase"])
    if t >= sig["u_step_t"]:
        u += sig["u_step"]
    ramp = min(max((t - sig["K_t0"]) / (sig["K_t1"] - sig["K_t0"]), 0.0), 1.0)
    K_i = sig["K_end"] * ramp
    F = sig["F1"] if t >= sig["F_t"] else sig["F0"]
    return u, K_i, F


def run_python(case: dict):
    sig = case["sig"]
    u0, K0, F0 = inputs_at(sig, 0.0)
    plant = EHAPlant(EHAParams(K_i=K0, **case["params"]), h_max=case["h_max"], u=u0, K_i=K0, F_ext=F0)
    out = []
    n = round(T_END / DT)
    for k in range(n):
        u, K_i, F = inputs_at(sig, k * DT)
        plant.set_inputs(u=u, K_i=K_i, F_ext=F)
        plant.advance(DT)
        out.append((plant.x_p, plant.p_a, plant.p_b, plant.quadrant, plant.cavitation))
    return out


def run_native(fmu: Native, case: dict):
    sig = case["sig"]
    assert fmu("Reset") == OK
    p = dict(case["params"])
    makeup = MAKEUP_LAWS.index(p.pop("makeup"))
    u0, K0, F0 = inputs_at(sig, 0.0)
    assert fmu.setup() == OK and fmu("EnterInitializationMode") == OK
    assert fmu.set(**p, h_max=case["h_max"], makeup=makeup, u=u0, K_i=K0, F_ext=F0) == OK, fmu.log
    assert fmu("ExitInitializationMode") == OK, fmu.log
    fn, c = fmu.function, fmu.component
    vin = (C.c_uint * 3)(*(fmu.vr[n] for n in ("u", "K_i", "F_ext")))
    vout = (C.c_uint * 3)(*(fmu.vr[n] for n in ("x_p", "p_a", "p_b")))
    vq = (C.c_uint * 1)(fmu.vr["quadrant"])
    vc = (C.c_uint * 1)(fmu.vr["cavitation"])
    xin, xout = (C.c_double * 3)(), (C.c_double * 3)()
    q, cav = (C.c_int * 1)(), (C.c_int * 1)()
    n3, n1 = C.c_size_t(3), C.c_size_t(1)
    set_real, get_real, do_step = fn("fmi2SetReal"), fn("fmi2GetReal"), fn("fmi2DoStep")
    get_int, get_bool = fn("fmi2GetInteger"), fn("fmi2GetBoolean")
    out = []
    t = 0.0
    h = C.c_double(DT)
    n = round(T_END / DT)
    for k in range(n):
        xin[0], xin[1], xin[2] = inputs_at(sig, k * DT)
        status = set_real(c, vin, n3, xin)
        status |= do_step(c, C.c_double(t), h, 1)
        status |= get_real(c, vout, n3, xout) | get_int(c, vq, n1, q) | get_bool(c, vc, n1, cav)
        assert status == OK, (k, fmu.log)
        t += DT
        out.append((xout[0], xout[1], xout[2], q[0], bool(cav[0])))
    return out


@pytest.fixture(scope="module")
def plant_fmu(unpacked):
    fmu = Native(unpacked["EHA"])
    yield fmu
    fmu.free()


def _same_to_the_bit(seed: int, ref: list, got: list) -> None:
    for k, (r, g) in enumerate(zip(ref, got)):
        assert g == r, (f"case {seed} step {k}: (x_p, p_a, p_b, quadrant, cavitation) = {g!r}, "
                        f"the Python plant's {r!r}")
    assert len(got) == len(ref) == round(T_END / DT)


@pytest.mark.slow
def test_c_plant_matches_python_plant(plant_fmu):
    laws = set()
    saturated = cavitated = quadrants = 0
    for seed in range(N_CASES):
        case = random_case(seed)
        laws.add(case["params"]["makeup"])
        ref = run_python(case)
        _same_to_the_bit(seed, ref, run_native(plant_fmu, case))
        sig = case["sig"]
        saturated += abs(sig["offset"]) + sig["amp"] + abs(sig["u_step"]) > case["params"]["u_max"]
        cavitated += any(r[4] for r in ref)
        quadrants += len({r[3] for r in ref}) >= 3
    print(f"\nplant differential test, {N_CASES} cases x {round(T_END / DT)} steps, equal to the bit: "
          f"{saturated} cases reach saturation, {cavitated} cavitate, {quadrants} visit >= 3 quadrants")
    # The cases must exercise what they claim to.
    assert laws == set(MAKEUP_LAWS)
    assert saturated >= N_CASES // 4 and quadrants >= N_CASES // 4 and cavitated >= N_CASES // 4


def test_c_plant_matches_python_plant_quick(plant_fmu):
    """Four of the cases (both laws, two of them cavitating), for a quick run without
    the slow marker."""
    cavitated = 0
    for seed in (0, 1, 3, 42):
        case = random_case(seed)
        ref = run_python(case)
        _same_to_the_bit(seed, ref, run_native(plant_fmu, case))
        cavitated += any(r[4] for r in ref)
    assert cavitated == 2
