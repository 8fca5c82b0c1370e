"""Value references at the edge: ``N`` (one past the last of an FMU's ``N`` variables)
is refused by every FMU, for every type, getter and setter, in initialization mode
and while stepping, and the message names that value reference; the references
below it are served.

An off-by-one bound (``vr > N`` instead of ``vr >= N``) reads and writes one element
past the FMU's tables: a check that only tries a far value (9999) cannot see it, and
the memory read may even fail a type check by chance, hence the exact message. Native
FMUs answer fmi2Error from the call; pythonfmu FMUs answer fmi2OK (they cannot return
fmi2Error), log the get as an error and refuse the next doStep with fmi2Discard naming
the value reference of the set. The calls run in a child interpreter: a read past the
end may crash it.
"""
from __future__ import annotations

import pytest

from .conftest import is_native
from .subproc import run_child

CHILD = r'''
import json, sys
from tests.compliance.fmi_host import Slave, OK
from fmpy.fmi2 import fmi2Boolean, fmi2Integer, fmi2Real, fmi2String, fmi2ValueReference

path = sys.argv[1]
TYPES = {"Real": (fmi2Real, 1.0), "Integer": (fmi2Integer, 1), "Boolean": (fmi2Boolean, 1),
         "String": (fmi2String, b"x")}
out = {}
for phase in ("initialization", "stepping"):
    for kind, (ctype, value) in TYPES.items():
        for op in ("get", "set"):
            s = Slave(path, "bounds")
            s.setup()
            s.status("fmi2EnterInitializationMode")
            if phase == "stepping":
                s.status("fmi2ExitInitializationMode")
            n = len(s.md.modelVariables)
            assert sorted(v.valueReference for v in s.md.modelVariables) == list(range(n))
            vr = (fmi2ValueReference * 1)(n)
            values = (ctype * 1)(value) if op == "set" else (ctype * 1)()
            before = len(s.log)
            status = s.status(f"fmi2{op.capitalize()}{kind}", vr, 1, values)
            log = [m for _, _, m in s.log[before:]]
            if phase == "initialization":
                s.status("fmi2ExitInitializationMode")
            before = len(s.log)
            step = s.step(0.0, 1e-3)
            step_log = [m for _, _, m in s.log[before:]]
            # the references below N of this type are served
            own = [v.valueReference for v in s.md.modelVariables if v.type == kind]
            served = None
            if own and op == "get" and kind != "String":
                vrs = (fmi2ValueReference * len(own))(*own)
                served = s.status(f"fmi2Get{kind}", vrs, len(own), (ctype * len(own))())
            out[f"{phase} {op} {kind}"] = dict(n=n, status=status, log=log, step=step, step_log=step_log,
                                                served=served)
            s.free()
print(json.dumps(out))
'''

CASES = [f"{phase} {op} {kind}" for phase in ("initialization", "stepping") for kind in
         ("Real", "Integer", "Boolean", "String") for op in ("get", "set")]


@pytest.fixture(scope="module", params=["EHA", "QFT_N", "QFT_FTC"])
def report(request, fmus, backend):
    rc, res, err = run_child(f"import sys; sys.argv = ['x', {str(fmus[request.param])!r}]\n" + CHILD, timeout=300)
    assert rc == 0 and res is not None, err[-3000:]
    return is_native(backend), res


def _expected(native: bool, op: str, kind: str, n: int) -> str:
    """The words of the log line that refuses value reference ``n``."""
    if native:
        return f"(value reference {n})" if kind == "String" else f": unknown value reference {n}"
    if kind == "String":
        return f"(vr [{n}])" if op == "get" else f"setString: valueReference {n} is not a String variable"
    return f"valueReference {n} is not a {'settable ' if op == 'set' else ''}{kind}"


@pytest.mark.parametrize("case", CASES)
def test_one_past_the_last_value_reference_is_refused(report, case):
    native, res = report
    r = res[case]
    _, op, kind = case.split()
    words = _expected(native, op, kind, r["n"])
    if native:
        assert r["status"] == 3 and any(m.endswith(words) for m in r["log"]), r  # fmi2Error
        assert r["step"] == 0, r  # nothing recorded: the instance steps on
    elif op == "get":
        assert r["status"] == 0 and any(words in m for m in r["log"]), r
        assert r["step"] == 0, r
    else:
        assert r["status"] == 0, r
        assert r["step"] == 2 and any(words in m for m in r["step_log"]), r  # fmi2Discard
    assert r["served"] in (None, 0), r
