"""The FMUs are thin: stepped through FMI they equal the in-process plant and controller
bit for bit, and the controllers sample only at t = n Ts."""
from __future__ import annotations

from pathlib import Path

import pytest

from controllers.designs import DESIGNS
from controllers.discrete import TwoDofController
from fmu_build.builtin import fmu_path
from model.params import NOMINAL
from model.plant import EHAPlant
from tests.compliance.fmi_host import OK, Slave


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("fmus")


def test_plant_fmu_equals_in_process(cache):
    p = NOMINAL.replace(m_L=150.0, k=65e3, makeup="ratio")
    plant = EHAPlant(p, u=0.0, K_i=1e-11)
    s = Slave(fmu_path("EHA", cache))
    assert s.init(m_L=150.0, k=65e3, makeup=1, K_i=1e-11) == OK
    t, h = 0.0, 2e-3
    quadrants = set()
    for k in range(600):
        u = 4.0 if k < 300 else -3.0
        plant.set_inputs(u=u)
        plant.advance(h)
        s.set(u=u)
        assert s.step(t, h) == OK
        t += h
        fmu = s.get("x_p", "v_p", "p_a", "p_b", "omega_m", "Q_l", "quadrant", "cavitation")
        ref = [plant.x_p, plant.v_p, plant.p_a, plant.p_b, plant.omega_m, plant.Q_l,
               plant.quadrant, plant.cavitation]
        assert fmu == ref, k
        quadrants.add(fmu[6])
    assert len(quadrants) >= 2  # extension and retraction both exercised
    s.free()


@pytest.mark.parametrize("name", ["N", "FTC"])
def test_controller_fmu_equals_in_process(cache, name):
    G, F = DESIGNS[name]
    Ts = 2e-3
    ref = TwoDofController((G.num(), G.den()), (F.num(), F.den()), Ts, u_max=3.0)
    s = Slave(fmu_path(f"QFT_{name}", cache))
    assert s.init(Ts=Ts, u_max=3.0) == OK
    t, h = 0.0, 5e-3  # communication step = 2.5 samples
    for k in range(400):
        r, y = 0.1, 0.08 * (1.0 - 0.99**k)
        s.set(r=r, y=y)
        assert s.step(t, h) == OK
        ref.advance(t, h, r, y)
        t += h
        assert s.get("u", "r_f", "e") == [ref.u, ref.r_f, ref.e], k
    assert ref.u != 0.0
    s.free()


def test_controller_samples_only_at_multiples_of_Ts(cache):
    """Communication step 0.25 ms, Ts = 1 ms: u changes only in steps starting at n Ts."""
    s = Slave(fmu_path("QFT_FTC", cache))
    assert s.init() == OK
    t, h = 0.0, 2.5e-4
    changes = []
    last = s.get("u")
    for k in range(200):
        s.set(r=0.1, y=1e-4 * k)  # a new measurement every communication step
        assert s.step(t, h) == OK
        u = s.get("u")
        if u != last:
            changes.append(k)
        last = u
        t += h
    assert changes and all(k % 4 == 0 for k in changes)
    assert len(changes) >= 45  # a sample every 4th step (the integrator moves each time)
    s.free()


def test_controller_fmu_preset_holds_and_equals_in_process(cache):
    """r_init/u_init: after exitInitializationMode the FMU holds u_init with r = y = r_init,
    bit for bit the in-process ``TwoDofController.preset``."""
    G, F = DESIGNS["FTC"]
    ref = TwoDofController((G.num(), G.den()), (F.num(), F.den()), 1e-3, u_max=10.0)
    ref.preset(0.15, 2.5)
    s = Slave(fmu_path("QFT_FTC", cache))
    assert s.init(r_init=0.15, u_init=2.5, r=0.15, y=0.15) == OK
    assert s.get("u", "r_f", "e") == [2.5, ref.r_f, ref.e]
    t, h = 0.0, 1e-3
    for k in range(50):
        assert s.step(t, h) == OK
        ref.advance(t, h, 0.15, 0.15)
        t += h
        u = s.get("u")
        assert u == ref.u and abs(u - 2.5) <= 1e-10, k
    s.free()


def test_controller_fmu_refuses_a_preset_it_cannot_hold(cache):
    """G_N has no integrator: u_init = 1 V at r = y is no steady state; the FMU says so."""
    s = Slave(fmu_path("QFT_N", cache))
    s.init(r_init=0.1, u_init=1.0)
    assert s.step(0.0, 1e-3) != OK
    assert "u_init = 1.0" in s.messages()[-1] and "no integrator" in s.messages()[-1]
    s.free()


# -- the FMU fast paths change nothing: a recorded trajectory -------------------------

RECORDED = Path(__file__).resolve().parent / "data" / "fmu_guard_trajectory.json"

_UNSTABLE = {  # G = 200 / (s - 1900): Tustin pole z = 39 at 1 ms, overflow after ~190 samples
    "G": {"num": [200.0], "den": [1.0, -1900.0], "discrete": False},
    "F": {"num": [1.0], "den": [1.0], "discrete": False},
    "Ts": 1e-3, "u_max": 1e300, "Ts_fixed": False,
    "units": {"r": "m", "y": "m", "u": "V"}, "description": "unstable test design",
}


def guard_trajectory(folder) -> dict:
    """Closed loop EHA + QFT_FTC through FMI, the error paths of get/set, and an
    unstable controller running into the overflow guard; every number as float.hex."""
    from fmu_build import assemble

    out: dict = {}
    p = Slave(fmu_path("EHA", folder), name="plant")
    c = Slave(fmu_path("QFT_FTC", folder), name="ctrl")
    assert p.init(K_i=0.0) == OK and c.init() == OK
    rows, t, h = [], 0.0, 1e-3
    names_p = ["x_p", "v_p", "p_a", "p_b", "p_L", "omega_m", "Q_l", "Q_l_lpm"]
    for k in range(1500):
        c.set(r=0.1 if t >= 0.01 else 0.0, y=p.get("x_p"))
        assert c.step(t, h) == OK
        p.set(u=c.get("u"), K_i=min(t, 1.0) * 2.4e-11, F_ext=-500.0 * (k % 300 < 150))
        assert p.step(t, h) == OK
        t += h
        rows.append([*c.get("u", "r_f", "e"), *p.get(*names_p)]
                    + [float(p.get("quadrant")), float(p.get("cavitation"))])
    import hashlib

    hexes = [[x.hex() for x in r] for r in rows]
    out["loop_sha256"] = hashlib.sha256(repr(hexes).encode()).hexdigest()
    out["loop_every_100"] = hexes[::100]
    # Error paths: statuses and messages of bad get/set calls, then recovery.
    from fmpy.fmi2 import fmi2Real, fmi2ValueReference

    def raw(fn, vrs, vals=None):
        a = (fmi2ValueReference * len(vrs))(*vrs)
        v = (fmi2Real * len(vrs))(*(vals or [0.0] * len(vrs)))
        return p.status(fn, a, len(vrs), v), [float(x).hex() for x in v]

    events = [
        raw("fmi2GetReal", [3, 999, 4]),
        raw("fmi2SetReal", [0, 3, 1], [1.0, 2.0, -1.0]),
        raw("fmi2SetReal", [0], [float("nan")]),
        [p.step(t, h)],
        raw("fmi2SetReal", [0, 1, 2], [0.5, 0.0, 0.0]),
        [p.step(t, h)],
    ]
    out["errors"] = [[st, vals] if len(ev) == 2 else [ev[0]]
                     for ev in events for st, vals in [ev if len(ev) == 2 else (ev[0], None)]]
    out["plant_messages"] = p.messages()
    p.free(), c.free()
    # The overflow guard.
    path = assemble.build("UnstableGuard", "controller", Path(folder) / "unstable", _UNSTABLE)
    u = Slave(path, name="unstable")
    assert u.init() == OK
    u.set(r=1.0, y=0.0)
    statuses, us, t = [], [], 0.0
    for _ in range(400):
        st = u.step(t, h)
        statuses.append(st)
        us.append(u.get("u").hex())
        if st == OK:
            t += h
    out["unstable_status"] = statuses
    out["unstable_u"] = us
    out["unstable_messages"] = u.messages()
    u.free()
    return out


def test_fast_paths_are_bit_identical_to_the_recorded_trajectory(tmp_path):
    """The recorded trajectory (tests/data/fmu_guard_trajectory.json) through the checked
    path: values, statuses and messages of the get/set fast paths are exactly the same."""
    import json
    import sys

    recorded = json.loads(RECORDED.read_text())
    got = json.loads(json.dumps(guard_trajectory(tmp_path / "fast")))
    for key in recorded:
        assert got[key] == recorded[key], key
    # The checked paths alone (the FMUs' runtimes are loaded in this process now).
    bases = [m.RobustSlave for n, m in list(sys.modules.items())
             if n.startswith("eha_fmu_rt_") and n.endswith(".fmi_base")]
    assert bases
    try:
        for b in bases:
            b.FAST_PATHS = False
        checked = json.loads(json.dumps(guard_trajectory(tmp_path / "checked")))
    finally:
        for b in bases:
            b.FAST_PATHS = True
    assert checked == got


def test_armed_closures_follow_mode_and_pending_record():
    """The per-step closures sit on the instance only in step mode with nothing pending:
    a refused value removes them (the checked path answers and records), a valid one
    puts them back, an FMU state restores them, terminate removes them."""
    from fmu_build.runtime.plant_slave import PlantSlave
    from model.interface import EHA

    vr = {v.name: v.value_reference for v in EHA.variables}
    s = PlantSlave(instance_name="armed")

    def armed():
        return {n for n in s._PER_STEP if n in s.__dict__}

    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    assert not armed()
    s.exit_initialization_mode()
    assert armed() == set(s._PER_STEP)
    for _ in range(3):  # the batch the master uses every step: served by the closures
        s.set_real([vr["u"], vr["K_i"]], [1.0, 0.0])
        assert s.do_step(s._t_last, 1e-3) is True
    assert s._last["set_real"][0] == [vr["u"], vr["K_i"]]
    state = s._get_fmu_state()
    s.set_real([vr["u"], vr["K_i"]], [float("nan"), 0.0])  # the same batch, refused
    assert not armed() and "u" in s._bad
    assert s.do_step(s._t_last, 1e-3) is False and "u = nan" in s.last_message
    s.set_real([vr["u"]], [2.0])
    assert armed() == set(s._PER_STEP)
    s.set_real([vr["K_i"]], [-1.0])
    assert not armed()
    s._set_fmu_state(state)
    assert armed() == set(s._PER_STEP) and s.plant is not None
    assert s.do_step(s._t_last, 1e-3) is True
    s.terminate()
    assert not armed()
    assert s.do_step(s._t_last, 1e-3) is False and "terminated" in s.last_message
