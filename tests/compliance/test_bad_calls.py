"""Every user mistake is answered with a status and a log line, never a crash.

pythonfmu cannot return fmi2Error, and a Python exception would be fmi2Fatal with
the instance gone. Our FMUs accept the offending call (status OK), record it, and
the next fmi2DoStep returns fmi2Discard with a message naming the variable and the
value, leaving the state as it was; a valid value, a restored FMU state or fmi2Reset
clear it. The calls run in a child interpreter so that a crash would show as a
failed test, not a dead test run.
"""
from __future__ import annotations

import pytest

from .subproc import run_child

CHILD = r'''
import json, math, sys
from tests.compliance.fmi_host import Slave, OK, DISCARD
from fmpy.fmi2 import fmi2ValueReference, fmi2Real, fmi2Boolean
import ctypes

path, kind = sys.argv[1], sys.argv[2]
out = {}

def fresh(**params):
    s = Slave(path, "bad")
    assert s.init(**params) == OK
    return s

def probe(s, t=0.0, h=1e-3):
    """(doStep status, last message)"""
    st = s.step(t, h)
    msgs = s.messages()
    return st, msgs[-1] if msgs else ""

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
    set_status = s.set(**{name: value})
    st, msg = probe(s, 1e-3)
    after = s.get(*OUTS)
    s.set(**GOOD)
    st_fixed = s.step(1e-3, 1e-3)
    repaired = s.get(*OUTS)
    ref = fresh()
    ref.set(**GOOD); ref.step(0.0, 1e-3); ref.step(1e-3, 1e-3)
    out[f"input {name}={value}"] = dict(set=set_status, step=st, msg=msg, kept=before == after,
                                        fixed=st_fixed, same_as_clean=repaired == ref.get(*OUTS))
    ref.free(); s.free()

# Bad parameters before initialization: exit init is OK, doStep refuses.
bad_params = {"plant": [("C", -1.0), ("alpha", 1.5), ("tau_m", float("nan")), ("makeup", 7),
                        ("h_max", -1e-3), ("m_L", -1.0)],
              "controller": [("Ts", 0.0), ("Ts", -1e-3), ("u_max", 0.0),
                             ("u_max", float("nan"))]}[kind]
for name, value in bad_params:
    s = Slave(path, "param")
    init = s.init(**{name: value})
    out[f"param {name}={value}"] = dict(init=init, step=probe(s))
    s.free()

# A fixed parameter written in step mode.
s = fresh()
pname, pvalue = ("C", 3e-12) if kind == "plant" else ("Ts", 2e-3)
out["fixed after init"] = dict(set=s.set(**{pname: pvalue}), step=probe(s))
s.free()

# Step sizes and communication points.
for label, t, h in (("h=0", 0.0, 0.0), ("h<0", 0.0, -1e-3), ("h=nan", 0.0, float("nan")),
                    ("t jump", 0.5, 1e-3), ("t back", -1e-3, 1e-3)):
    s = fresh()
    out[label] = probe(s, t, h)
    out[label + " then ok"] = s.step(0.0, 1e-3)
    s.free()

# Setting what cannot be set: an output, an unknown value reference.
s = fresh()
out["set output"] = dict(set=s.set(**{OUTS[0]: 1.0}), step=probe(s))
s.free()
s = fresh()
vr = (fmi2ValueReference * 1)(9999)
out["set unknown vr"] = dict(set=s.status("fmi2SetReal", vr, 1, (fmi2Real * 1)(1.0)),
                             step=probe(s))
val = (fmi2Real * 1)()
out["get unknown vr"] = dict(get=s.status("fmi2GetReal", vr, 1, val), value=val[0])
s.free()

# After terminate; reset brings the instance back; Terminated flag after Discard.
s = fresh()
s.set(**{bad_inputs[0][0]: bad_inputs[0][1]})
probe(s)
flag = fmi2Boolean()
s.status("fmi2GetBooleanStatus", 3, ctypes.byref(flag))
out["terminated flag"] = bool(flag.value)
assert s.status("fmi2Terminate") == OK
out["after terminate"] = probe(s)
out["reset"] = s.status("fmi2Reset")
out["after reset"] = [s.init(), s.step(0.0, 1e-3)]
s.free()
print(json.dumps(out))
'''

CASES = {"EHA": "plant", "QFT_N": "controller", "QFT_FTC": "controller"}


@pytest.fixture(scope="module", params=list(CASES))
def report(request, fmus):
    name = request.param
    code = f"import sys; sys.argv = ['x', {str(fmus[name])!r}, {CASES[name]!r}]\n" + CHILD
    rc, res, err = run_child(code)
    assert rc == 0 and res is not None, err[-3000:]  # the host survived every call
    return CASES[name], res


def test_before_initialization(report):
    _, r = report
    st, msg = r["before_init"]
    assert st == 2 and "fmi2ExitInitializationMode" in msg


def test_bad_inputs(report):
    kind, r = report
    cases = {k: v for k, v in r.items() if k.startswith("input ")}
    assert len(cases) == (4 if kind == "plant" else 2)
    for key, c in cases.items():
        name, value = key[len("input "):].split("=")
        assert c["set"] == 0, key  # accepted (pythonfmu cannot return fmi2Error)
        assert c["step"] == 2, key  # fmi2Discard
        assert f"{name} = {value}" in c["msg"], (key, c["msg"])
        assert c["kept"], key  # outputs (state) unchanged by the refused step
        assert c["fixed"] == 0 and c["same_as_clean"], key  # repaired: as if never happened


def test_bad_parameters(report):
    kind, r = report
    cases = {k: v for k, v in r.items() if k.startswith("param ")}
    for key, c in cases.items():
        name = key[len("param "):].split("=")[0]
        assert c["init"] == 0, key
        st, msg = c["step"]
        assert st == 2 and name in msg, (key, msg)


def test_fixed_parameter_after_init(report):
    _, r = report
    c = r["fixed after init"]
    assert c["set"] == 0 and c["step"][0] == 2 and "fixed" in c["step"][1]


@pytest.mark.parametrize("label", ["h=0", "h<0", "h=nan", "t jump", "t back"])
def test_bad_steps(report, label):
    _, r = report
    st, msg = r[label]
    assert st == 2 and ("step size" in msg or "communication point" in msg), msg
    assert r[label + " then ok"] == 0  # nothing recorded: the right call goes through


def test_unsettable_and_unknown(report):
    _, r = report
    assert r["set output"]["set"] == 0 and r["set output"]["step"][0] == 2
    assert "cannot be set" in r["set output"]["step"][1]
    assert r["set unknown vr"]["set"] == 0 and "9999" in r["set unknown vr"]["step"][1]
    # An unknown value reference on get: OK with 0.0 and an error log line (no fmi2Error).
    assert r["get unknown vr"] == {"get": 0, "value": 0.0}


def test_terminate_and_reset(report):
    _, r = report
    assert r["terminated flag"] is True  # pythonfmu sets Terminated on Discard
    st, msg = r["after terminate"]
    assert st == 2 and "terminated" in msg
    assert r["reset"] == 0 and r["after reset"] == [0, 0]
