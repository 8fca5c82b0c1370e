"""The native FMUs follow the master's time at any step count: near 1e5 s (the 1e8th step
at 1 ms) a master stepping t0 + n h and one summing its steps are both accepted, the next
expected point is the master's point plus its step exactly (no running sum of the FMU's
own that drifts), a point off by more than the tolerance is refused, and the controller
takes exactly one sample per step there as it does from t = 0."""
from __future__ import annotations

import ctypes as C
import math

import pytest

from fmu_build.builtin import fmu_path

from .host import ERROR, OK, Native, unpack

T0 = 1e5 - 0.5  # s; an ulp of 1e5 s is 1.5e-11 s
H = 1e-3
STEPS = 2000
LAST_SUCCESSFUL_TIME = 2  # fmi2StatusKind


def last_time(inst) -> float:
    t = C.c_double()
    assert inst("GetRealStatus", LAST_SUCCESSFUL_TIME, C.byref(t)) == OK
    return t.value


@pytest.fixture(scope="module")
def unpacked(native_cache, tmp_path_factory) -> dict:
    """The native plant and FTC controller for linux64 only, extracted."""
    root = tmp_path_factory.mktemp("time_check")
    return {name: unpack(fmu_path(name, cache_dir=native_cache, backend="native", platforms="linux64"), root / name)
            for name in ("EHA", "QFT_FTC")}


@pytest.fixture
def plant(unpacked):
    inst = Native(unpacked["EHA"], logging_on=True)
    assert inst.init(T0) == OK, inst.log
    yield inst
    inst.free()


@pytest.mark.parametrize("grid", ["t0 + n h", "running sum"])
def test_the_plant_follows_the_master_time_near_1e5_s(plant, grid):
    t = T0
    for n in range(STEPS):
        if grid == "t0 + n h":
            t = T0 + n * H
        assert plant.step(t, H) == OK, (n, t, plant.messages())
        assert last_time(plant) == t + H, n
        t = t + H


def test_a_point_beyond_the_tolerance_is_refused_near_1e5_s(plant):
    # tolerance: 1e-12 of the time (1e-7 s here) plus 1e-6 of the step (1e-9 s)
    assert plant.step(T0, H) == OK
    t = T0 + H + 9e-8
    assert plant.step(t, H) == OK, plant.messages()
    assert plant.step(t + H + 5e-5, H) == ERROR  # a twentieth of a step late
    assert "is not the last communication point" in plant.messages()[-1]
    assert plant.step(t + H, H) == OK, plant.messages()


def run_controller(folder, t0):
    """u of QFT_FTC over STEPS steps from t0 with the same inputs each step."""
    inst = Native(folder, logging_on=True)
    try:
        assert inst.init(t0) == OK, inst.log
        out = []
        for n in range(STEPS):
            assert inst.set(r=0.01, y=0.004 * math.sin(0.01 * n)) == OK
            assert inst.step(t0 + n * H, H) == OK, (n, inst.messages())
            out.append(inst.get("u"))
        return out
    finally:
        inst.free()


def test_the_controller_samples_once_per_step_near_1e5_s(unpacked):
    # time-invariant: the same inputs give the same outputs bit for bit from 0 and near 1e5 s,
    # unless a step near 1e5 s takes two samples or none
    assert run_controller(unpacked["QFT_FTC"], T0) == run_controller(unpacked["QFT_FTC"], 0.0)
