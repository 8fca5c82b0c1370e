"""The status inquiries of the native FMUs called out of order.

FMI 2.0 allows fmi2GetStatus, fmi2GetRealStatus, fmi2GetIntegerStatus,
fmi2GetBooleanStatus and fmi2GetStringStatus only once stepping has begun: while
instantiated or in initialization mode each is fmi2Error with a log line naming the
function and the state, and writes nothing to its output. Once stepping, the same
calls answer (fmi2OK for the kinds the FMUs provide, fmi2Discard for the others).
"""
from __future__ import annotations

import ctypes as C

import pytest

from .host import DISCARD, ERROR, OK, Native

# fmi2StatusKind: fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated
DO_STEP, PENDING, LAST_TIME, TERMINATED = 0, 1, 2, 3

#: (function, status kind, ctype of the output, what it answers while stepping)
CALLS = [
    ("GetStatus", DO_STEP, C.c_int, DISCARD),
    ("GetRealStatus", LAST_TIME, C.c_double, OK),
    ("GetIntegerStatus", PENDING, C.c_int, DISCARD),
    ("GetBooleanStatus", TERMINATED, C.c_int, OK),
    ("GetStringStatus", PENDING, C.c_char_p, DISCARD),
]
SENTINEL = {C.c_int: -7, C.c_double: -7.5, C.c_char_p: b"untouched"}


@pytest.mark.parametrize("name", ["EHA", "QFT_N", "QFT_FTC"])
@pytest.mark.parametrize("state", ["instantiated", "initialization mode"])
@pytest.mark.parametrize("fn, kind, ctype, stepping", CALLS, ids=[c[0] for c in CALLS])
def test_status_inquiries_out_of_order_are_errors(unpacked, name, state, fn, kind, ctype, stepping):
    fmu = Native(unpacked[name])
    try:
        if state == "initialization mode":
            assert fmu.setup() == OK and fmu("EnterInitializationMode") == OK
        out = ctype(SENTINEL[ctype])
        assert fmu(fn, kind, C.byref(out)) == ERROR
        assert fmu.messages(ERROR)[-1] == f"fmi2{fn}: illegal call sequence: not allowed in state '{state}'"
        assert out.value == SENTINEL[ctype]  # nothing written
        if state == "instantiated":
            assert fmu.setup() == OK and fmu("EnterInitializationMode") == OK
        assert fmu("ExitInitializationMode") == OK
        assert fmu.step(0.0, 1e-3) == OK
        assert fmu(fn, kind, C.byref(out)) == stepping  # the same call answers once stepping
        if fn == "GetRealStatus":
            assert out.value == 1e-3  # fmi2LastSuccessfulTime: the end of the step just taken
        if fn == "GetBooleanStatus":
            assert out.value == 0  # not terminated
    finally:
        fmu.free()
