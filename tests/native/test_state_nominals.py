"""The Model Exchange plant's state nominals come from the interface table
(``model.interface.EHA_STATE_NOMINALS``): the model description of each FMI version
declares them on the state variables, and fmi2/fmi3GetNominalsOfContinuousStates
return the same values in state-vector order."""
from __future__ import annotations

import ctypes

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Model
from fmpy.fmi3 import FMU3Model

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
    cls = FMU2Model if version == 2 else FMU3Model
    m = cls(guid=md.guid if version == 2 else md.instantiationToken, unzipDirectory=folder,
            modelIdentifier=md.modelExchange.modelIdentifier, instanceName="nominals")
    m.instantiate()
    try:
        if version == 2:
            m.setupExperiment(startTime=0.0)
        m.enterInitializationMode()
        m.exitInitializationMode()
        out = (ctypes.c_double * len(WANT))()
        if version == 2:
            m.fmi2GetNominalsOfContinuousStates(m.component, out, len(WANT))
        else:
            m.fmi3GetNominalsOfContinuousStates(m.component, out, len(WANT))
        assert list(out) == WANT
    finally:
        m.terminate()
        m.freeInstance()
