"""Cost of one doStep of the native plant FMU through ctypes (issue 9 target: <= 1 us at
the nominal plant), beside the Python plant's step and the bare ctypes call.

    python benchmarks/native_step.py [--steps 20000] [--repeat 7]

Variants, alternated within every repeat, medians of CPU time (``time.thread_time``)
per 1 ms plant step:

- ``native doStep``: ``fmi2DoStep`` of the native EHA.fmu through ctypes (no
  argtypes, prebuilt ctypes arguments), inputs held (u = 1 V);
- ``ctypes floor``: ``fmi2GetReal`` with no variables, the cost of a ctypes call
  into the FMU that does no work; ``native doStep`` minus it is the C code's time;
- ``Python plant``: ``model.plant.EHAPlant.advance(1e-3)`` in-process.

Cases: the nominal plant, with the full leak, and the stiffest corner of Table 1.
The target applies to the nominal plant; exit status 1 when it is missed.
"""
from __future__ import annotations

import argparse
import ctypes as C
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fmu_build import native  # noqa: E402
from model.params import NOMINAL  # noqa: E402
from model.plant import EHAPlant  # noqa: E402
from tests.native.host import OK, Native, unpack  # noqa: E402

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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000, help="doSteps per variant and repeat")
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        fmu_file = native.build_builtin("EHA", Path(tmp) / "fmu", windows=False)
        fmu = Native(unpack(fmu_file, Path(tmp) / "EHA"))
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
    met = got <= TARGET_US
    print(f"native doStep at the {TARGET_CASE} plant: {got:.3f} us (target <= {TARGET_US:g} us, medians of "
          f"thread CPU time: {'met' if met else 'NOT met'})")
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
