"""The native EHA.fmu as a Model Exchange FMU (FMI 2.0), against the DOP853 reference.

fmpy integrates it with CVode (``fmpy.simulate_fmu``, rtol 1e-10), the inputs held
piecewise constant over 50 ms samples (fmpy stops at each input discontinuity), and
the result is compared with ``tests/reference.py`` (DOP853, rtol 1e-11, terminal mode
events) on the same inputs. The event times are those of fmi2EnterEventMode for state
events (fmpy's call log, the last fmi2SetTime before it), against the reference's
located mode changes.
"""
from __future__ import annotations

import ctypes
import math
import re

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Model
from fmpy.validation import validate_fmu

from cosim.fmi import Instance, ListLog
from model.interface import EHA_EVENT_INDICATORS, EHA_STATE_NOMINALS, EHA_STATES
from model.params import MAKEUP_LAWS, NOMINAL
from model.plant import derivatives, equilibrium
from tests.reference import sampled_loop

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

TS, N = 0.05, 300  # 15 s of 50 ms input samples
K_I = 1.2e-11

#: The four-quadrant runs without cavitation: (makeup law, amplitude [V], offset [V]) of
#: u = A sin(2 pi 0.3 t) + offset, sampled every TS, against a 30 kN/m spring. The ratio
#: law reverses without sliding on v_p = 0 at 5 V (at 2 V it slides, and the reference
#: itself then moves by 3.5e-4 m between rtol 1e-11 and 1e-13).
CASES = {"charge": (2.0, 0.3), "ratio": (5.0, -0.3)}

#: The cavitating run: charge law, a charge pressure of 0.2 bar, 300 kg, a 5 V square
#: wave (period 2 s). x_p of the Model Exchange plant (pressures held at 0) against the
#: reference (which lets them go negative), measured: 8.1e-4 m; against the
#: co-simulation plant (RK4, pressures clamped at the end of each sub-step, 1 ms
#: steps): 5.3e-5 m.
CAVITATION = dict(p_c=2e4, m_L=300.0)
CAVITATION_BOUND_REF = 1e-3
CAVITATION_BOUND_CS = 1e-4


def _profile(amplitude, offset):
    return lambda i, x: amplitude * math.sin(2 * math.pi * 0.3 * i * TS) + offset


def _held_input(control):
    """u held over each sample interval, as fmpy's input (a repeated time: a step)."""
    tt = np.repeat(np.arange(N + 1) * TS, 2)[1:-1]
    uu = np.repeat([control(i, 0.0) for i in range(N)], 2)
    return np.array(list(zip(tt, uu)), dtype=[("time", float), ("u", float)])


def _me_run(fmu, makeup, control, outputs=("x_p", "quadrant", "cavitation"), **params):
    signal = _held_input(control)
    calls: list[str] = []
    res = simulate_fmu(str(fmu), fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-10,
                       stop_time=N * TS, output_interval=TS, input=signal, record_events=True,
                       start_values={"K_i": K_I, "k": 30e3, "makeup": MAKEUP_LAWS.index(makeup), **params},
                       output=list(outputs), fmi_call_logger=calls.append)
    events, t = [], None
    for line in calls:
        if re.match(r"fmi[23]SetTime", line):
            t = float(re.search(r"time=([-+0-9.eE]+)", line).group(1))
        elif re.match(r"fmi[23]EnterEventMode", line) and abs(t / TS - round(t / TS)) > 1e-9:
            events.append(t)  # a state event (not an input sample)
    # at the samples: the last row of each sample time (after any event there)
    on_sample = res[np.abs(res["time"] / TS - np.round(res["time"] / TS)) < 1e-9]
    _, last = np.unique(on_sample["time"][::-1], return_index=True)
    return res, on_sample[::-1][last], np.array(sorted(events))


@pytest.fixture(scope="module")
def eha(native_fmus):
    return native_fmus["EHA"]


@pytest.fixture(scope="module")
def eha3(native_cache):
    from fmu_build.builtin import fmu_path

    return fmu_path("EHA", cache_dir=native_cache, backend="native", fmi_version=3)


def test_fmi2_eha_offers_model_exchange_and_co_simulation(eha):
    assert validate_fmu(str(eha)) == []
    md = read_model_description(str(eha))
    assert md.modelExchange.modelIdentifier == md.coSimulation.modelIdentifier == "EHA"
    assert md.numberOfEventIndicators == 4
    assert [d.variable.name for d in md.derivatives] == [f"der({s})" for s in EHA_STATES]
    assert [d.variable.derivative.name for d in md.derivatives] == list(EHA_STATES)


def test_fmi3_eha_offers_model_exchange_too(eha3):
    assert validate_fmu(str(eha3)) == []
    md = read_model_description(str(eha3))
    assert md.modelExchange.modelIdentifier == md.coSimulation.modelIdentifier == "EHA"
    assert [d.variable.name for d in md.derivatives] == [f"der({s})" for s in EHA_STATES]
    assert [e.variable.name for e in md.eventIndicators] == list(EHA_EVENT_INDICATORS)


def test_fmi3_model_exchange_is_the_fmi2_one_bit_for_bit(eha, eha3):
    """The same CVode run through fmpy's FMU2Model and FMU3Model: same rows, same events."""
    control = _profile(*CASES["charge"])
    r2, _, ev2 = _me_run(eha, "charge", control, outputs=("x_p", "p_a", "quadrant"))
    r3, _, ev3 = _me_run(eha3, "charge", control, outputs=("x_p", "p_a", "quadrant"))
    assert r3.tobytes() == r2.tobytes() and len(ev2) > 10
    assert ev3.tobytes() == ev2.tobytes()


@pytest.mark.parametrize("makeup", sorted(CASES))
def test_model_exchange_plant_matches_the_reference(eha, makeup):
    p = NOMINAL.replace(K_i=K_I, k=30e3, makeup=makeup)
    control = _profile(*CASES[makeup])
    ref_events: list = []
    ref = sampled_loop(p, N, TS, control, K_i=lambda t: K_I, events=ref_events)
    res, at, events = _me_run(eha, makeup, control)
    assert len(at) == N + 1
    assert np.max(np.abs(at["x_p"] - ref)) < 1e-7
    assert set(res["quadrant"]) == {1, 2, 3, 4}
    assert not res["cavitation"].any()
    ref_t = np.array(sorted(t for t, _ in ref_events))
    assert len(events) == len(ref_t) > 10
    assert np.max(np.abs(events - ref_t)) < 1e-6


def _square(i, x):
    return 5.0 if (i * TS) % 2.0 < 1.0 else -5.0


def test_model_exchange_cavitation_is_held_at_zero(eha):
    p = NOMINAL.replace(K_i=K_I, k=30e3, makeup="charge", **CAVITATION)
    ref = sampled_loop(p, N, TS, _square, K_i=lambda t: K_I)
    res, at, events = _me_run(eha, "charge", _square, outputs=("x_p", "p_a", "p_b", "cavitation"), **CAVITATION)
    assert res["cavitation"].any() and len(events) > 10
    # the root finder stops within its tolerance past p = 0, then the pressure is held at 0
    assert min(res["p_a"].min(), res["p_b"].min()) > -1e-3
    held = res[res["cavitation"]]
    assert np.all((held["p_a"] == 0.0) | (held["p_b"] == 0.0))
    cs = simulate_fmu(str(eha), fmi_type="CoSimulation", stop_time=N * TS, output_interval=1e-3,
                      input=_held_input(_square), output=["x_p"],
                      start_values={"K_i": K_I, "k": 30e3, "makeup": 0, **CAVITATION})
    cs_at = cs[np.abs(cs["time"] / TS - np.round(cs["time"] / TS)) < 1e-9]
    assert np.max(np.abs(at["x_p"] - ref)) < CAVITATION_BOUND_REF
    assert np.max(np.abs(at["x_p"] - cs_at["x_p"])) < CAVITATION_BOUND_CS


def _model(fmu):
    md = read_model_description(str(fmu))
    m = FMU2Model(guid=md.guid, unzipDirectory=extract(str(fmu)), modelIdentifier="EHA", instanceName="me")
    m.instantiate()
    m.setupExperiment(startTime=0.0)
    m.enterInitializationMode()
    return md, m


def test_derivatives_are_the_plants_right_hand_side(eha):
    md, m = _model(eha)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    m.setReal([vr["u"], vr["K_i"]], [1.5, K_I])
    m.exitInitializationMode()
    m.newDiscreteStates()
    m.enterContinuousTimeMode()
    rng = np.random.default_rng(7)
    x0, v0, pa, pb, w, side = equilibrium(NOMINAL, K_i=K_I)
    x = (ctypes.c_double * 5)()
    dx = (ctypes.c_double * 5)()
    for _ in range(20):
        state = np.array([x0, v0, pa, pb, w]) + rng.normal(size=5) * [1e-3, 1e-3, 1e4, 1e4, 1.0]
        x[:] = state
        m.setContinuousStates(x, 5)
        m.getDerivatives(dx, 5)
        want = derivatives(NOMINAL, *state, 1.5, K_I, 0.0, side, True)
        np.testing.assert_allclose(list(dx), want, rtol=1e-14, atol=1e-300)
        assert m.getReal([vr[f"der({s})"] for s in EHA_STATES]) == list(dx)
    m.terminate()
    m.freeInstance()


def test_model_exchange_bad_calls_are_refused(eha):
    md, m = _model(eha)
    m.exitInitializationMode()
    me = Instance("me-cs", eha, md, ListLog(), 0.0, interface="modelExchange")
    assert me.setup_experiment(0.0, None) == me.enter_initialization_mode() == me.exit_initialization_mode() == 0
    # a co-simulation call on a Model Exchange instance
    assert me.call("fmi2DoStep", ctypes.c_double(0.0), ctypes.c_double(1e-3), ctypes.c_int(1)) == 3
    assert "fmi2DoStep" in me.log[-1][2], me.log
    me.free()
    m.newDiscreteStates()
    with pytest.raises(FMICallException, match=r"status 3 \(error\)"):  # states are set in continuous-time mode only
        m.setContinuousStates((ctypes.c_double * 5)(), 5)
    m.enterContinuousTimeMode()
    nan = (ctypes.c_double * 5)(0.0, 0.0, float("nan"), 0.0, 0.0)
    with pytest.raises(FMICallException, match=r"status 3 \(error\)"):
        m.setContinuousStates(nan, 5)
    with pytest.raises(FMICallException, match=r"status 3 \(error\)"):  # the wrong number of states
        m.getDerivatives((ctypes.c_double * 4)(), 4)
    with pytest.raises(FMICallException, match=r"status 3 \(error\)"):  # in continuous-time mode: no event iteration
        m.newDiscreteStates()
    m.terminate()
    m.freeInstance()


KNOWNS = (*EHA_STATES, "u", "K_i", "F_ext")


@pytest.mark.parametrize("makeup", MAKEUP_LAWS)
@pytest.mark.parametrize("F_ext", [-2e4, 2e4])  # the two V2 sides at the equilibrium start
def test_directional_derivatives_are_the_jacobian(eha, makeup, F_ext):
    md, m = _model(eha)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    m.setReal([vr["u"], vr["K_i"], vr["F_ext"]], [1.5, K_I, F_ext])
    m.setInteger([vr["makeup"]], [MAKEUP_LAWS.index(makeup)])
    m.exitInitializationMode()
    m.newDiscreteStates()
    m.enterContinuousTimeMode()
    x = (ctypes.c_double * 5)()
    dx = (ctypes.c_double * 5)()
    m.getContinuousStates(x, 5)
    x0 = np.array(list(x)) + [1e-3, 2e-3, 1e4, -1e4, 5.0]  # off equilibrium, moving (extending)
    inputs0 = {"u": 1.5, "K_i": K_I, "F_ext": F_ext}
    nominal = {**EHA_STATE_NOMINALS, "u": 1.0, "K_i": 1e-11, "F_ext": 1e4}  # finite-difference scales

    def rhs(name=None, delta=0.0):
        state, inputs = x0.copy(), dict(inputs0)
        if name in EHA_STATES:
            state[EHA_STATES.index(name)] += delta
        elif name:
            inputs[name] += delta
        m.setReal([vr[k] for k in inputs], list(inputs.values()))
        x[:] = state
        m.setContinuousStates(x, 5)
        m.getDerivatives(dx, 5)
        return np.array(list(dx))

    unknowns = [vr[f"der({s})"] for s in EHA_STATES]
    for name in KNOWNS:
        rhs()
        analytic = np.array(m.getDirectionalDerivative(unknowns, [vr[name]], [1.0]))
        h = 1e-6 * nominal[name]
        fd = (rhs(name, h) - rhs(name, -h)) / (2 * h)
        scale = np.abs(fd) + np.abs(analytic) + 1e-300
        assert np.all(np.abs(analytic - fd) <= 1e-6 * scale + 1e-9 * np.max(scale)), (name, analytic, fd)
    rhs()
    # a state's own derivative is the identity; a seed combines the columns linearly
    assert m.getDirectionalDerivative([vr["x_p"]], [vr["x_p"], vr["v_p"]], [2.0, 3.0]) == [2.0]
    with pytest.raises(FMICallException, match=r"status 3 \(error\)"):  # p_L is neither
        m.getDirectionalDerivative([vr["p_L"]], [vr["x_p"]], [1.0])
    m.terminate()
    m.freeInstance()
