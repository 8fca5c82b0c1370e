"""FMI statuses of the native FMUs: fmi2Error for bad values, unknown
value references, outputs set, calls out of order; bad parameters rejected at
fmi2ExitInitializationMode with a log line naming them; fmi2Discard only from a
doStep that cannot complete; log categories honoured by fmi2SetDebugLogging."""
from __future__ import annotations

import ctypes as C
import math

import pytest

from fmu_build.native.generate import parameter_rules
from model.params import check_value
from model.plant import EHAPlant

from .host import DISCARD, ERROR, MODEL_EXCHANGE, OK, Native


@pytest.fixture
def eha(unpacked):
    fmu = Native(unpacked["EHA"])
    yield fmu
    fmu.free()


@pytest.fixture
def ctrl(unpacked):
    fmu = Native(unpacked["QFT_FTC"])
    yield fmu
    fmu.free()


def _last_error(fmu):
    errors = fmu.messages(ERROR)
    assert errors, "an fmi2Error must come with a log line"
    return errors[-1]


def test_instantiate_refuses_wrong_guid_type_and_name(unpacked):
    fmu = Native(unpacked["EHA"], guid="{not-the-guid}", instantiate=False)
    assert not fmu.instantiate()
    assert "GUID" in fmu.log[-1][2]
    ctrl = Native(unpacked["QFT_N"], instantiate=False)
    assert not ctrl.instantiate(fmu_type=MODEL_EXCHANGE)  # a controller has no continuous states
    assert "co-simulation only" in ctrl.log[-1][2]
    fmu = Native(unpacked["EHA"], instantiate=False)
    assert not fmu.instantiate(fmu_type=7)
    assert "neither fmi2ModelExchange nor fmi2CoSimulation" in fmu.log[-1][2]
    assert fmu.instantiate(fmu_type=MODEL_EXCHANGE)  # the plant offers both
    fmu.free()
    assert not fmu.instantiate(name="")
    assert fmu.instantiate(name="ok")
    fmu.free()


@pytest.mark.parametrize("call", [
    lambda f: f.step(0.0, 1e-3),                       # doStep before initialization
    lambda f: f("ExitInitializationMode"),             # exit without enter
    lambda f: f("Terminate"),                          # terminate before initialization
    lambda f: f.get_typed("Real", ["x_p"])[0],         # get while only instantiated
    lambda f: f("CancelStep"),
])
def test_calls_out_of_order_in_instantiated_state(eha, call):
    assert call(eha) == ERROR
    assert "illegal call sequence" in _last_error(eha) or "no step is pending" in _last_error(eha)


def test_calls_out_of_order_later(eha):
    assert eha.init() == OK
    assert eha.setup() == ERROR                         # setupExperiment after initialization
    assert eha("EnterInitializationMode") == ERROR
    assert eha("ExitInitializationMode") == ERROR
    assert eha.step(0.0, 1e-3) == OK
    assert eha("Terminate") == OK
    assert eha.step(1e-3, 1e-3) == ERROR                # after terminate
    assert eha.set(u=1.0) == ERROR
    assert eha.get_typed("Real", ["x_p"])[0] == OK      # get stays allowed
    assert eha("Reset") == OK
    assert eha.init() == OK and eha.step(0.0, 1e-3) == OK


@pytest.mark.parametrize("name, value, words", [
    ("u", math.nan, "not finite"),
    ("u", math.inf, "not finite"),
    ("K_i", -1e-12, "must be >= 0"),
    ("alpha", 1.5, "outside [0, 1]"),
    ("m_L", -1.0, "must be >= 0"),
    ("x_p", 0.1, "cannot be set"),                       # an output
])
def test_bad_values_are_errors_and_change_nothing(eha, name, value, words):
    assert eha.setup() == OK and eha("EnterInitializationMode") == OK
    before = eha.get_typed("Real", [name])[1][0]
    assert eha.set_typed("Real", ["u", name], [2.0, value]) == ERROR
    msg = _last_error(eha)
    assert name in msg and words in msg, msg
    assert eha.get_typed("Real", [name])[1][0] == before
    assert eha.get_typed("Real", ["u"])[1][0] == 0.0  # all or nothing


def test_integer_boolean_and_unknown_references(eha):
    assert eha.setup() == OK and eha("EnterInitializationMode") == OK
    assert eha.set_typed("Integer", ["makeup"], [2]) == ERROR
    assert "makeup" in _last_error(eha)
    assert eha.set_typed("Integer", ["quadrant"], [1]) == ERROR        # output
    assert eha.set_typed("Boolean", ["cavitation"], [1]) == ERROR      # output
    assert eha.set_typed("Real", [9999], [1.0]) == ERROR
    assert "unknown value reference 9999" in _last_error(eha)
    assert eha.get_typed("Real", [9999])[0] == ERROR
    assert eha.set_typed("Real", ["makeup"], [1.0]) == ERROR           # wrong type
    assert "Integer variable, not Real" in _last_error(eha)
    assert eha.get_typed("Integer", ["x_p"])[0] == ERROR
    vr = (C.c_uint * 1)(0)
    assert eha("GetString", vr, C.c_size_t(1), (C.c_char_p * 1)()) == ERROR
    assert eha("SetString", vr, C.c_size_t(1), (C.c_char_p * 1)(b"x")) == ERROR
    assert eha("SetReal", None, C.c_size_t(1), None) == ERROR
    assert eha("SetReal", None, C.c_size_t(0), None) == OK


def test_fixed_parameter_after_initialization(eha):
    assert eha.init() == OK
    assert eha.set(m_L=100.0) == ERROR
    assert "fixed" in _last_error(eha) and "m_L" in _last_error(eha)
    assert eha.set(u=1.0) == OK  # inputs stay settable


@pytest.mark.parametrize("name, rule", parameter_rules())
def test_parameter_rules_match_model_params(unpacked, name, rule):
    """Every plant parameter: the values model.params refuses are refused at exit
    initialization (those the declared min/max already refuse at the set)."""
    for value in (-1.0, 0.0, 0.5, 1.0, 1.5, 2.0):
        fmu = Native(unpacked["EHA"])
        try:
            assert fmu.setup() == OK and fmu("EnterInitializationMode") == OK
            set_status = fmu.set(**{name: value})
            exit_status = fmu("ExitInitializationMode") if set_status == OK else ERROR
            try:
                EHAPlant(h_max=value) if name == "h_max" else check_value(name, value)
                python_ok = True
            except ValueError:
                python_ok = False
            assert (exit_status == OK) == python_ok, (name, value, fmu.log)
            if set_status == OK and exit_status == ERROR:
                msg = _last_error(fmu)
                assert "fmi2ExitInitializationMode" in msg and f"parameter {name} " in msg, msg
                assert fmu.step(0.0, 1e-3) == ERROR  # still in initialization mode
        finally:
            fmu.free()


def test_bad_controller_parameters(ctrl):
    assert ctrl.setup() == OK and ctrl("EnterInitializationMode") == OK
    assert ctrl.set(Ts=-1e-3) == ERROR            # below the declared min
    assert ctrl.set(Ts=0.0) == ERROR
    assert "Ts" in _last_error(ctrl)
    assert ctrl.set(u_max=0.0) == OK              # inside the declared bounds, but not > 0
    assert ctrl("ExitInitializationMode") == ERROR
    assert "parameter u_max" in _last_error(ctrl)
    assert ctrl.set(u_max=10.0, u_init=12.0) == OK
    assert ctrl("ExitInitializationMode") == ERROR  # the preset cannot hold u beyond u_max
    assert "r_init" in _last_error(ctrl) and "u_max" in _last_error(ctrl)
    assert ctrl.set(u_init=3.0) == OK
    assert ctrl("ExitInitializationMode") == OK


def test_step_arguments(eha):
    assert eha.init() == OK
    for t, h in ((0.0, 0.0), (0.0, -1e-3), (0.0, math.nan), (0.0, math.inf), (0.5, 1e-3), (math.nan, 1e-3)):
        assert eha.step(t, h) == ERROR, (t, h)
        assert "fmi2DoStep" in _last_error(eha)
    assert eha.step(0.0, 1e-3) == OK
    assert eha.step(1e-3 + 1e-15, 1e-3) == OK  # nanosecond-rounded times are accepted


def test_discard_only_where_a_step_cannot_complete(unpacked):
    eha = Native(unpacked["EHA"], logging_on=True)  # Discard lines are logged with loggingOn
    try:
        _discard_only_where_a_step_cannot_complete(eha)
    finally:
        eha.free()


def _discard_only_where_a_step_cannot_complete(eha):
    assert eha.init(u=1.0) == OK
    assert eha.step(0.0, 0.5) == OK
    assert eha.messages(DISCARD) == []
    x = eha.get("x_p")
    assert eha.step(0.5, 1e6) == DISCARD             # would take more than 1e8 RK4 sub-steps
    assert eha.messages(DISCARD) == ["fmi2DoStep: a step of 1e+06 s would take more than 1e+08 RK4 sub-steps; "
                                     "take smaller communication steps"]
    t = C.c_double()
    assert eha("GetRealStatus", 2, C.byref(t)) == OK  # fmi2LastSuccessfulTime
    assert t.value == 0.5
    term = C.c_int()
    assert eha("GetBooleanStatus", 3, C.byref(term)) == OK and term.value == 0  # fmi2Terminated: a refusal is no ending
    assert eha.get("x_p") == x                        # state kept at the last good point
    assert eha.step(0.5, 1e-3) == ERROR               # step failed: terminate, reset or restore
    assert eha("Terminate") == OK
    status = C.c_int()
    assert eha("GetStatus", 0, C.byref(status)) == DISCARD  # a status the FMU cannot give


def test_log_categories(unpacked):
    fmu = Native(unpacked["EHA"], logging_on=False)
    try:
        assert fmu.set(u=math.nan) == ERROR
        assert fmu.log and fmu.log[-1][1] == "logStatusError"     # errors on by default
        fmu.log.clear()
        assert fmu("SetDebugLogging", 0, C.c_size_t(0), None) == OK  # all off
        assert fmu.set(u=math.nan) == ERROR and not fmu.log
        cats = (C.c_char_p * 1)(b"logStatusDiscard")
        assert fmu("SetDebugLogging", 1, C.c_size_t(1), cats) == OK
        assert fmu.set(u=math.nan) == ERROR and not fmu.log       # errors still off
        assert fmu.init(u=1.0) == OK
        assert fmu.step(0.0, 1e6) == DISCARD
        assert [c for _, c, _ in fmu.log] == ["logStatusDiscard"]
        bad = (C.c_char_p * 1)(b"logNothing")
        assert fmu("SetDebugLogging", 1, C.c_size_t(1), bad) == ERROR  # unknown category
        cats = (C.c_char_p * 1)(b"logAll")
        assert fmu("SetDebugLogging", 1, C.c_size_t(1), cats) == OK
        fmu.log.clear()
        assert fmu.set(u=math.nan) == ERROR and fmu.log           # logAll passes everything
    finally:
        fmu.free()


def test_outputs_follow_inputs_and_parameters(eha):
    """Q_l depends directly on K_i (ModelStructure): a get after a set sees it; in
    initialization mode the outputs follow the parameters set so far."""
    assert eha.setup() == OK and eha("EnterInitializationMode") == OK
    x0 = eha.get("x_p")
    assert eha.set(x_p0=0.05) == OK
    assert eha.get("x_p") == 0.05 and x0 == 0.0
    assert eha("ExitInitializationMode") == OK
    assert eha.set(K_i=1e-11) == OK
    p_a, p_b, Q_l = eha.get("p_a", "p_b", "Q_l")
    assert Q_l == 1e-11 * (p_a - p_b) != 0.0


def test_unsupported_functions(eha):
    assert eha.init() == OK
    assert eha("GetDirectionalDerivative", None, C.c_size_t(0), None, C.c_size_t(0), None, None) == ERROR
    assert eha("SetRealInputDerivatives", None, C.c_size_t(0), None, None) == ERROR
    assert eha("GetRealOutputDerivatives", None, C.c_size_t(0), None, None) == ERROR
