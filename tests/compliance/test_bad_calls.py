"""Every user mistake is answered with a status and a log line, never a crash.

Native FMUs (C) answer as FMI 2.0 asks: fmi2Error from the offending call itself
(NaN/inf or out-of-range values, unknown value references, outputs that are set,
fixed parameters set after initialization, bad step sizes and communication points,
calls out of order), a bad parameter at fmi2ExitInitializationMode at the latest,
each with a log line naming it; fmi2Reset brings the instance back.

pythonfmu cannot return fmi2Error, and a Python exception would be fmi2Fatal with
the instance gone. Those FMUs accept the offending call (status OK), record it, and
the next fmi2DoStep returns fmi2Discard with a message naming the variable and the
value, leaving the state as it was; a valid value, a restored FMU state or fmi2Reset
clear it.

The calls run in a child interpreter so that a crash would show as a failed test,
not a dead test run.
"""
from __future__ import annotations

import math
import re

import pytest

from .conftest import is_native
from .subproc import run_child

CHILD = r'''
import json, math, sys
from tests.compliance.fmi_host import Slave, OK, WARNING, DISCARD
from fmpy.fmi2 import fmi2ValueReference, fmi2Real, fmi2Boolean
import ctypes

path, kind = sys.argv[1], sys.argv[2]
out = {}

def fresh(**params):
    s = Slave(path, "bad")
    assert s.init(**params) == OK
    return s

def probe(s, t=0.0, h=1e-3):
    # (doStep status, last message)
    st = s.step(t, h)
    msgs = s.messages()
    return st, msgs[-1] if msgs else ""

def logged(s, call):
    # (status of call(), the log lines above fmi2OK it wrote)
    n = len(s.log)
    st = call()
    return st, [m for level, _, m in s.log[n:] if level >= WARNING]

def recovers(s, steps=2):
    # fmi2Reset, initialize again, step: the run equals a fresh instance's
    st = [s.status("fmi2Reset"), s.init()]
    s.set(**GOOD)
    st += [s.step(k * 1e-3, 1e-3) for k in range(steps)]
    ref = fresh()
    ref.set(**GOOD)
    for k in range(steps):
        ref.step(k * 1e-3, 1e-3)
    same = s.get(*OUTS) == ref.get(*OUTS)
    ref.free()
    return max(st) == OK and same

OUTS = ("x_p", "p_a", "omega_m") if kind == "plant" else ("u", "r_f", "e")
GOOD = {"u": 1.0, "K_i": 0.0, "F_ext": 0.0} if kind == "plant" else {"r": 0.1, "y": 0.01}

# Before initialization.
s = Slave(path, "early")
out["before_init"] = probe(s)
s.free()

# Bad inputs: accepted, recorded, refused, state kept, repaired.
bad_inputs = {"plant": [("u", float("nan")), ("u", float("inf")), ("K_i", -1e-12),
                        ("F_ext", float("-inf"))],
              "controller": [("r", float("nan")), ("y", float("inf"))]}[kind]
for name, value in bad_inputs:
    s = fresh()
    s.set(**GOOD)
    assert s.step(0.0, 1e-3) == OK
    before = s.get(*OUTS)
    set_status, set_log = logged(s, lambda: s.set(**{name: value}))
    at_set = s.get(*OUTS)
    st, msg = probe(s, 1e-3)
    after = s.get(*OUTS)
    s.set(**GOOD)
    st_fixed = s.step(1e-3, 1e-3)
    repaired = s.get(*OUTS)
    ref = fresh()
    ref.set(**GOOD); ref.step(0.0, 1e-3); ref.step(1e-3, 1e-3)
    clean = ref.get(*OUTS)
    out[f"input {name}={value}"] = dict(set=set_status, set_log=set_log, step=st, msg=msg,
                                        kept_at_set=before == at_set, kept=before == after,
                                        held=after == clean, fixed=st_fixed,
                                        same_as_clean=repaired == clean, recovers=recovers(s))
    ref.free(); s.free()

# Bad parameters before initialization: checked at fmi2ExitInitializationMode.
bad_params = {"plant": [("C", -1.0), ("alpha", 1.5), ("tau_m", float("nan")), ("makeup", 7),
                        ("h_max", -1e-3), ("m_L", -1.0)],
              "controller": [("Ts", 0.0), ("Ts", -1e-3), ("u_max", 0.0),
                             ("u_max", float("nan"))]}[kind]
for name, value in bad_params:
    s = Slave(path, "param")
    setup = [s.setup(), s.status("fmi2EnterInitializationMode")]
    start = s.get(name)
    set_status, set_log = logged(s, lambda: s.set(**{name: value}))
    kept = s.get(name) == start
    exit_status, exit_log = logged(s, lambda: s.status("fmi2ExitInitializationMode"))
    out[f"param {name}={value}"] = dict(init=max(setup + [set_status, exit_status]), setup=max(setup),
                                        set=set_status, set_log=set_log, kept=kept,
                                        exit=exit_status, exit_log=exit_log,
                                        step=probe(s), recovers=recovers(s))
    s.free()

# A fixed parameter written in step mode.
s = fresh()
pname, pvalue = ("C", 3e-12) if kind == "plant" else ("Ts", 2e-3)
set_status, set_log = logged(s, lambda: s.set(**{pname: pvalue}))
out["fixed after init"] = dict(set=set_status, set_log=set_log, step=probe(s), recovers=recovers(s))
s.free()

# Step sizes and communication points.
for label, t, h in (("h=0", 0.0, 0.0), ("h<0", 0.0, -1e-3), ("h=nan", 0.0, float("nan")),
                    ("t jump", 0.5, 1e-3), ("t back", -1e-3, 1e-3)):
    s = fresh()
    out[label] = probe(s, t, h)
    out[label + " then ok"] = s.step(0.0, 1e-3)
    out[label + " recovers"] = recovers(s)
    s.free()

# Setting what cannot be set: an output, an unknown value reference.
s = fresh()
set_status, set_log = logged(s, lambda: s.set(**{OUTS[0]: 1.0}))
out["set output"] = dict(set=set_status, set_log=set_log, step=probe(s), recovers=recovers(s))
s.free()
s = fresh()
vr = (fmi2ValueReference * 1)(9999)
set_status, set_log = logged(s, lambda: s.status("fmi2SetReal", vr, 1, (fmi2Real * 1)(1.0)))
out["set unknown vr"] = dict(set=set_status, set_log=set_log, step=probe(s), recovers=recovers(s))
s.free()
s = fresh()
val = (fmi2Real * 1)()
get_status, get_log = logged(s, lambda: s.status("fmi2GetReal", vr, 1, val))
out["get unknown vr"] = dict(get=get_status, value=val[0])
out["get unknown vr log"] = get_log
s.free()

# Calls out of order: initialization mode entered twice, setup after initialization.
s = fresh()
out["enter init twice"] = logged(s, lambda: s.status("fmi2EnterInitializationMode"))
s.free()
s = fresh()
out["setup after init"] = logged(s, lambda: s.setup())
s.free()

# After terminate; reset brings the instance back; Terminated flag after Discard.
s = fresh()
s.set(**{bad_inputs[0][0]: bad_inputs[0][1]})
probe(s)
flag = fmi2Boolean()
s.status("fmi2GetBooleanStatus", 3, ctypes.byref(flag))
out["terminated flag"] = bool(flag.value)
out["terminate after bad input"] = s.status("fmi2Terminate")
s.free()
s = fresh()
s.set(**GOOD)
out["terminate"] = [s.step(0.0, 1e-3), s.status("fmi2Terminate")]
out["after terminate"] = probe(s, 1e-3)
out["reset"] = s.status("fmi2Reset")
out["after reset"] = [s.init(), s.step(0.0, 1e-3)]
s.free()
print(json.dumps(out))
'''

CASES = {"EHA": "plant", "QFT_N": "controller", "QFT_FTC": "controller"}

# Statuses: fmi2OK, fmi2Discard, fmi2Error.
OK, DISCARD, ERROR = 0, 2, 3


@pytest.fixture(scope="module", params=list(CASES))
def report(request, fmus, backend):
    name = request.param
    code = f"import sys; sys.argv = ['x', {str(fmus[name])!r}, {CASES[name]!r}]\n" + CHILD
    rc, res, err = run_child(code)
    assert rc == 0 and res is not None, err[-3000:]  # the host survived every call
    return CASES[name], is_native(backend), res


def _names(lines, *words):
    """Some log line contains every one of ``words``."""
    return any(all(w in line for w in words) for line in lines)


def _names_value(lines, name, value: str):
    """Some log line names variable ``name`` and shows ``value`` (any float format)."""
    v = float(value)
    for line in lines:
        if name in line:
            for token in re.findall(r"(?<![a-z])[-+]?(?:nan|inf|\d[\d.]*(?:e[-+]?\d+)?)(?![a-z])",
                                    line.lower()):
                f = float(token)
                if f == v or (math.isnan(f) and math.isnan(v)):
                    return True
    return False


def test_before_initialization(report):
    _, native, r = report
    st, msg = r["before_init"]
    if native:  # a call out of order
        assert st == ERROR and "fmi2DoStep" in msg, (st, msg)
    else:
        assert st == DISCARD and "fmi2ExitInitializationMode" in msg


def test_bad_inputs(report):
    kind, native, r = report
    cases = {k: v for k, v in r.items() if k.startswith("input ")}
    assert len(cases) == (4 if kind == "plant" else 2)
    for key, c in cases.items():
        name, value = key[len("input "):].split("=")
        assert c["kept_at_set"], key  # outputs (state) unchanged by the refused value
        assert c["recovers"], key  # fmi2Reset: as if it never happened
        if native:  # refused where it is set, with a log line naming variable and value
            assert c["set"] == ERROR, key
            assert _names_value(c["set_log"], name, value), (key, c["set_log"])
            # The input keeps its last valid value: the next step is the clean run's.
            assert c["step"] == OK and c["held"], key
        else:
            assert c["kept"], key
            assert c["set"] == OK, key  # accepted (pythonfmu cannot return fmi2Error)
            assert c["step"] == DISCARD, key
            assert f"{name} = {value}" in c["msg"], (key, c["msg"])
            assert c["fixed"] == OK and c["same_as_clean"], key  # repaired: as if never happened


def test_bad_parameters(report):
    kind, native, r = report
    cases = {k: v for k, v in r.items() if k.startswith("param ")}
    assert len(cases) == (6 if kind == "plant" else 4)
    for key, c in cases.items():
        name = key[len("param "):].split("=")[0]
        assert c["recovers"], key
        if native:  # refused when set (outside its declared range) or at exit init at the latest
            assert c["setup"] == OK, key
            if c["set"] == OK:  # inside the declared range: fmi2ExitInitializationMode checks it
                assert c["exit"] == ERROR and _names(c["exit_log"], name), (key, c)
                assert c["step"][0] == ERROR, key  # still in initialization mode: no step
            else:  # refused, the parameter keeps its valid value and the run goes on with it
                assert c["set"] == ERROR and _names(c["set_log"], name), (key, c)
                assert c["kept"] and c["exit"] == OK and c["step"][0] == OK, (key, c)
        else:
            assert c["init"] == OK, key
            st, msg = c["step"]
            assert st == DISCARD and name in msg, (key, msg)


def test_fixed_parameter_after_init(report):
    kind, native, r = report
    c = r["fixed after init"]
    assert c["recovers"]
    if native:
        assert c["set"] == ERROR and _names(c["set_log"], "C" if kind == "plant" else "Ts"), c
    else:
        assert c["set"] == OK and c["step"][0] == DISCARD and "fixed" in c["step"][1]


@pytest.mark.parametrize("label", ["h=0", "h<0", "h=nan", "t jump", "t back"])
def test_bad_steps(report, label):
    _, native, r = report
    st, msg = r[label]
    assert r[label + " recovers"]
    assert r[label + " then ok"] == OK  # nothing recorded: the right call goes through
    if native:
        assert st == ERROR
        assert "communicationStepSize" in msg or "communication point" in msg, msg
    else:
        assert st == DISCARD
        assert "step size" in msg or "communication point" in msg, msg


def test_unsettable_and_unknown(report):
    kind, native, r = report
    out, unknown = r["set output"], r["set unknown vr"]
    assert out["recovers"] and unknown["recovers"]
    if native:
        assert out["set"] == ERROR and _names(out["set_log"], "x_p" if kind == "plant" else "u"), out
        assert unknown["set"] == ERROR and _names(unknown["set_log"], "9999"), unknown
        assert r["get unknown vr"]["get"] == ERROR and _names(r["get unknown vr log"], "9999")
    else:
        assert out["set"] == OK and out["step"][0] == DISCARD
        assert "cannot be set" in out["step"][1]
        assert unknown["set"] == OK and "9999" in unknown["step"][1]
        # An unknown value reference on get: OK with 0.0 and an error log line (no fmi2Error).
        assert r["get unknown vr"] == {"get": OK, "value": 0.0}


def test_calls_out_of_order(report):
    _, native, r = report
    for key in ("enter init twice", "setup after init"):
        st, log = r[key]
        if native:
            assert st == ERROR and log, (key, st, log)
        else:
            assert st == OK, key  # pythonfmu's C layer does not check the calling sequence


def test_terminate_and_reset(report):
    _, native, r = report
    assert r["terminate"] == [OK, OK]
    st, msg = r["after terminate"]
    assert r["reset"] == OK and r["after reset"] == [OK, OK]
    if native:
        assert st == ERROR and "fmi2DoStep" in msg, (st, msg)
    else:
        assert st == DISCARD and "terminated" in msg
        assert r["terminated flag"] is True  # pythonfmu sets Terminated on Discard
        assert r["terminate after bad input"] == OK
