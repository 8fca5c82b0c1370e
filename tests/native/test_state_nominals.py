"""The Model Exchange plant's state nominals come from the interface table
(``model.interface.EHA_STATE_NOMINALS``): the model description of each FMI version
declares them on the state variables, and fmi2/fmi3GetNominalsOfContinuousStates
return the same values in state-vector order."""
from __future__ import annotations

import ctypes
from pathlib import Path

import pytest
from fmpy import extract, read_model_description

from cosim.fmi import Instance, ListLog
from fmu_build.builtin import fmu_path
from model.interface import EHA_STATE_NOMINALS, EHA_STATES

WANT = [EHA_STATE_NOMINALS[s] for s in EHA_STATES]


@pytest.fixture(scope="module", params=[2, 3])
def plant(request, native_cache, tmp_path_factory):
    """(FMI version, unpacked folder, model description) of the native plant (linux64)."""
    fmu = fmu_path("EHA", cache_dir=native_cache, backend="native", platforms="linux64", fmi_version=request.param)
    folder = extract(str(fmu), str(tmp_path_factory.mktemp(f"nominals{request.param}")))
    return request.param, folder, read_model_description(folder)


def test_the_model_description_declares_the_table_nominals(plant):
    _, _, md = plant
    by_name = {v.name: v for v in md.modelVariables}
    assert [float(by_name[s].nominal) for s in EHA_STATES] == WANT
    assert all(v.nominal is None for v in md.modelVariables if v.name not in EHA_STATES)


def test_the_fmu_returns_the_table_nominals(plant):
    version, folder, md = plant
    inst = Instance("nominals", Path(folder), md, ListLog(), 0.0, interface="modelExchange")
    try:
        assert inst.setup_experiment(0.0, None) == 0
        assert inst.enter_initialization_mode() == inst.exit_initialization_mode() == 0, inst.log
        out = (ctypes.c_double * len(WANT))()
        assert inst.call(inst.fn("GetNominalsOfContinuousStates"), out, ctypes.c_size_t(len(WANT))) == 0, inst.log
        assert list(out) == WANT
    finally:
        inst.terminate()
        inst.free()
