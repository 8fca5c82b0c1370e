"""Released value references stay: the table of them is data (tests/data/released_value_references.json)."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from controllers.interface import controller_interface
from fmu_build.catalog import NAMES, design_config
from fmu_build.model_description import model_description_xml
from fmu_build.native.generate import model_data_header
from fmu_build.runtime.fmi_base import RobustSlave
from model.interface import EHA, EHA_ME, EHA_STATES

RELEASED = json.loads((Path(__file__).parent / "data" / "released_value_references.json").read_text())


def _changed(released: dict, interface) -> list[str]:
    have = {v.name: v.value_reference for v in interface.variables}
    return [f"{name}: released {vr}, now {have.get(name, 'missing')}" for name, vr in released.items()
            if have.get(name) != vr]


def test_the_plant_keeps_its_released_references():
    assert _changed(RELEASED["EHA"], EHA) == []
    assert _changed(RELEASED["EHA (Model Exchange)"], EHA_ME) == []


@pytest.mark.parametrize("name", [n for n in NAMES if n != "EHA"])
def test_every_controller_keeps_the_released_references(name):
    assert _changed(RELEASED["QFT_N"], controller_interface(name, design_config(name))) == []


def test_a_new_variable_takes_a_new_reference():
    """References are unique within each interface, so a new one cannot reuse a released one."""
    for interface in (EHA, EHA_ME, controller_interface("QFT_N", design_config("QFT_N"))):
        refs = [v.value_reference for v in interface.variables]
        assert len(set(refs)) == len(refs)


# -- the table's order is free: references come from the rows, never from positions ------

def _reordered(interface):
    """A copy of ``interface`` with its rows in reverse order (same variables, same references)."""
    return replace(interface, variables=tuple(reversed(interface.variables)), unit_definitions={})


def _interfaces():
    return {"EHA": EHA, "EHA_ME": EHA_ME, "QFT_N": controller_interface("QFT_N", design_config("QFT_N"))}


def _artifacts(interface) -> list[str]:
    kind, config = ("plant", None) if interface.model_name == "EHA" else ("controller", design_config("QFT_N"))
    me = {} if interface.states else None
    return [model_data_header(kind, interface, "guid", config),
            *(model_description_xml(interface, interface.model_name, guid="guid", generation_tool="t",
                                    capabilities={}, generation_date="d", fmi_version=fv, model_exchange=me)
              for fv in (2, 3))]


@pytest.mark.parametrize("key", ["EHA", "EHA_ME", "QFT_N"])
def test_reordering_the_rows_changes_no_generated_reference(key):
    """model_data.h and both model descriptions come out byte for byte the same."""
    interface = _interfaces()[key]
    shuffled = _reordered(interface)
    assert [v.name for v in shuffled.variables] != [v.name for v in interface.variables]
    assert _artifacts(shuffled) == _artifacts(interface)


@pytest.mark.parametrize("key", ["EHA", "EHA_ME", "QFT_N"])
def test_reordering_the_rows_keeps_the_pythonfmu_registration(key):
    """The pythonfmu runtime registers each variable under its own reference."""
    interface = _interfaces()[key]
    for itf in (interface, _reordered(interface)):
        slave = RobustSlave(interface=itf, instance_name="vr")
        slave.bind({v.name: ((lambda: 0), None) for v in itf.variables})
        assert {vr: var.name for vr, var in slave.vars.items()} == \
            {v.value_reference: v.name for v in interface.variables}


def test_two_variables_may_not_share_a_reference():
    u, y = EHA.variable("u"), EHA.variable("x_p")
    with pytest.raises(ValueError, match="u and x_p share value reference 0"):
        replace(EHA, variables=(u, replace(y, value_reference=0)))


def test_references_leave_no_gap():
    """pythonfmu numbers 0 .. N-1 and the native FMUs index arrays by reference."""
    u, y = EHA.variable("u"), EHA.variable("x_p")
    with pytest.raises(ValueError, match="without gaps; 1 is unused"):
        replace(EHA, variables=(u, replace(y, value_reference=2)))


def test_outputs_are_grouped_states_first():
    """The plant's outputs read states (state-vector order), derived signals, then the mode."""
    outputs = [v.name for v in EHA.variables if v.causality == "output"]
    assert outputs[:len(EHA_STATES)] == list(EHA_STATES)
    assert outputs[-2:] == ["quadrant", "cavitation"]
