"""Cost of one doStep of the native plant FMU through ctypes (target: <= 1 us at the
nominal plant), beside the Python plant's step and the bare ctypes call; and of one
Model Exchange evaluation (derivatives and event indicators) through ctypes and in C
alone (target: <= 0.1 us in C).

    python benchmarks/native_step.py [--steps 20000] [--repeat 7]

Variants, alternated within every repeat, medians of CPU time (``time.thread_time``)
per 1 ms plant step:

- ``native doStep``: ``fmi2DoStep`` of the native EHA.fmu through ctypes (no
  argtypes, prebuilt ctypes arguments), inputs held (u = 1 V);
- ``ctypes floor``: ``fmi2GetReal`` with no variables, the cost of a ctypes call
  into the FMU that does no work; ``native doStep`` minus it is the C code's time;
- ``Python plant``: ``model.plant.EHAPlant.advance(1e-3)`` in-process.

Cases: the nominal plant, with the full leak, and the stiffest corner of Table 1.
The doStep target applies to the nominal plant.

Model Exchange, the same EHA.fmu instantiated as fmi2ModelExchange in continuous-time
mode (u = 1 V, the equilibrium start), alternated within every repeat:

- ``ME ctypes``: ``fmi2SetContinuousStates`` + ``fmi2GetDerivatives`` +
  ``fmi2GetEventIndicators`` through ctypes (prebuilt arguments), what a Python
  integrator pays per right-hand side;
- ``ME C``: the same three calls from C (``benchmarks/me_eval.c``, the binary loaded
  with dlopen), what a C host's integrator pays.

Exits 1 when a printed target is missed.
"""
from __future__ import annotations

import argparse
import ctypes as C
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fmpy.fmi2 import fmi2EventInfo  # noqa: E402

from fmu_build import native  # noqa: E402
from model.params import NOMINAL  # noqa: E402
from model.plant import EHAPlant  # noqa: E402
from tests.native.host import MODEL_EXCHANGE, OK, Native, unpack  # noqa: E402

CASES = {
    "nominal": ({}, 0.0),
    "nominal, K_i 2.4e-11": ({}, 2.4e-11),
    "stiffest: m_L 0, C 2.2e-12": ({"m_L": 0.0, "C": 2.2e-12}, 2.4e-11),
}
DT = 1e-3
#: most CPU time [us] of one native doStep at the nominal plant
TARGET_US = 1.0
TARGET_CASE = "nominal"


def native_steps(fmu: Native, params: dict, K_i: float, n: int) -> float:
    assert fmu("Reset") == OK and fmu.init(u=1.0, K_i=K_i, **params) == OK, fmu.log
    step, c = fmu.lib.fmi2DoStep, C.c_void_p(fmu.c)
    h, flag = C.c_double(DT), C.c_int(1)
    times = [C.c_double(k * DT) for k in range(n)]
    t0 = time.thread_time()
    for t in times:
        step(c, t, h, flag)
    elapsed = time.thread_time() - t0
    assert fmu.get("x_p") > 0.0
    return elapsed / n


def ctypes_floor(fmu: Native, n: int) -> float:
    get, c = fmu.lib.fmi2GetReal, C.c_void_p(fmu.c)
    vr, nvr, out = (C.c_uint * 1)(0), C.c_size_t(0), (C.c_double * 1)()
    t0 = time.thread_time()
    for _ in range(n):
        get(c, vr, nvr, out)
    return (time.thread_time() - t0) / n


def python_steps(params: dict, K_i: float, n: int) -> float:
    plant = EHAPlant(NOMINAL.replace(**params), u=1.0, K_i=K_i)
    advance = plant.advance
    t0 = time.thread_time()
    for _ in range(n):
        advance(DT)
    return (time.thread_time() - t0) / n


def me_ctypes(fmu: Native, n: int) -> float:
    """Thread CPU time of one set-states + derivatives + event indicators through ctypes."""
    L, c = fmu.lib, C.c_void_p(fmu.c)
    x, dx, z = (C.c_double * 5)(), (C.c_double * 5)(), (C.c_double * 4)()
    nx, nz = C.c_size_t(5), C.c_size_t(4)
    assert L.fmi2GetContinuousStates(c, x, nx) == OK
    set_x, get_dx, get_z = L.fmi2SetContinuousStates, L.fmi2GetDerivatives, L.fmi2GetEventIndicators
    t0 = time.thread_time()
    for _ in range(n):
        set_x(c, x, nx)
        get_dx(c, dx, nx)
        get_z(c, z, nz)
    return (time.thread_time() - t0) / n


def me_instance(folder: Path) -> Native:
    """The unpacked EHA.fmu in continuous-time mode at its equilibrium start, u = 1 V."""
    fmu = Native(folder, instantiate=False)
    assert fmu.instantiate(fmu_type=MODEL_EXCHANGE)
    assert fmu.init(u=1.0) == OK, fmu.log
    info = fmi2EventInfo()
    assert fmu.lib.fmi2NewDiscreteStates(C.c_void_p(fmu.c), C.byref(info)) == OK
    assert fmu.lib.fmi2EnterContinuousTimeMode(C.c_void_p(fmu.c)) == OK
    return fmu


def me_c_program(tmp: Path) -> Path:
    """benchmarks/me_eval.c compiled here (the FMI headers from fmpy)."""
    exe = tmp / "me_eval"
    cc = native.find_compiler()
    headers = native.builder._fmi_header_dir()
    subprocess.run([*cc, "-O2", "-std=c99", "-I", str(headers), str(ROOT / "benchmarks" / "me_eval.c"), "-o",
                    str(exe), "-ldl"], check=True)
    return exe


def me_c(exe: Path, binary: Path, guid: str, vr_u: int, n: int) -> float:
    out = subprocess.run([str(exe), str(binary), guid, str(vr_u), str(n)], capture_output=True, text=True,
                         check=True).stdout
    return float(out.split()[0]) * 1e-9


def model_exchange(tmp: Path, folder: Path, steps: int, repeat: int) -> bool:
    """Print the Model Exchange table; True when the C target is met."""
    fmu = me_instance(folder)
    exe = me_c_program(tmp)
    binary = folder / "binaries" / "linux64" / "EHA.so"
    py, cc = [], []
    for _ in range(repeat):
        py.append(me_ctypes(fmu, steps))
        cc.append(me_c(exe, binary, fmu.guid, fmu.vr["u"], 50 * steps))
    fmu.free()
    p, c = statistics.median(py) * 1e6, statistics.median(cc) * 1e6
    print(f"\n{'Model Exchange evaluation':28s} {'ctypes':>11s} {'C alone':>11s}")
    print(f"{'set x, get dx, get z':28s} {p:8.3f} us {c:8.3f} us")
    print(f"target: ME evaluation in C <= 0.1 us: {'met' if c <= 0.1 else 'MISSED'}")
    return c <= 0.1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000, help="doSteps per variant and repeat")
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        fmu_file = native.build_builtin("EHA", Path(tmp) / "fmu", windows=False)
        folder = unpack(fmu_file, Path(tmp) / "EHA")
        fmu = Native(folder)
        py_n = max(1, args.steps // 10)  # the Python plant is ~100x slower
        print(f"{'case':28s} {'native doStep':>14s} {'ctypes floor':>13s} {'C only':>9s} "
              f"{'Python plant':>13s} {'Python/native':>14s}")
        medians = {}
        for name, (params, K_i) in CASES.items():
            nat, floor, py = [], [], []
            for _ in range(args.repeat):  # alternate the variants
                nat.append(native_steps(fmu, params, K_i, args.steps))
                floor.append(ctypes_floor(fmu, args.steps))
                py.append(python_steps(params, K_i, py_n))
            n, f, p = (statistics.median(x) * 1e6 for x in (nat, floor, py))
            medians[name] = n
            print(f"{name:28s} {n:11.3f} us {f:10.3f} us {n - f:6.3f} us {p:10.2f} us {p / n:13.1f}x")
        fmu.free()
        got = medians[TARGET_CASE]
        step_ok = got <= TARGET_US
        print(f"native doStep at the {TARGET_CASE} plant: {got:.3f} us (target <= {TARGET_US:g} us, medians of "
              f"thread CPU time: {'met' if step_ok else 'MISSED'})")
        me_ok = model_exchange(Path(tmp), folder, args.steps, args.repeat)
    return 0 if step_ok and me_ok else 1


if __name__ == "__main__":
    sys.exit(main())
