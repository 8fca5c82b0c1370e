"""Released value references stay: the table of them is data (tests/data/released_value_references.json)."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from controllers.interface import controller_interface
from fmu_build.catalog import NAMES, design_config
from model.interface import EHA, EHA_ME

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
