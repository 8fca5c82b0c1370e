"""Fixtures of the FMI compliance suite: the built-in FMUs, built once per session
into a private cache (which also exercises ``fmu_build.builtin.fmu_path``)."""
from __future__ import annotations

import pytest

from fmu_build.builtin import NAMES, fmu_path


@pytest.fixture(scope="session")
def fmu_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("fmu_cache")


@pytest.fixture(scope="session")
def fmus(fmu_cache) -> dict:
    """{"EHA": path, "QFT_N": path, "QFT_FTC": path}"""
    return {name: fmu_path(name, cache_dir=fmu_cache) for name in NAMES}
