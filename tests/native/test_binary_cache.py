"""The native builder's binary cache: an unchanged library is copied from the cache without
starting the compiler; a change of any input (a source, a flag, the compiler) compiles it
again."""
from __future__ import annotations

import shutil
import subprocess
import zipfile

import pytest

from fmu_build import builtin
from fmu_build.native import builder

NAME = "QFT_N"
LIBRARY = f"binaries/linux64/{NAME}.so"


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """One FMU cache for the module: its first build fills the binary cache."""
    return tmp_path_factory.mktemp("binary_cache")


@pytest.fixture
def compiles(cache, monkeypatch):
    """The compiler commands the builder starts (a list, filled as builds run)."""
    monkeypatch.setenv("EHA_FMU_CACHE", str(cache))
    started = []
    run = subprocess.run

    def counting_run(cmd, *args, **kwargs):
        if "-shared" in cmd:
            started.append(cmd)
        return run(cmd, *args, **kwargs)

    monkeypatch.setattr(builder.subprocess, "run", counting_run)
    return started


def build(dest):
    """Build the controller FMU for linux64; its library's bytes."""
    kind, config = builtin.spec(NAME)
    fmu = builder.build(NAME, kind, dest, config, platforms="linux64")
    with zipfile.ZipFile(fmu) as zf:
        return zf.read(LIBRARY)


@pytest.fixture
def warm(compiles, tmp_path):
    """The library built once (compiled unless an earlier test of the module did)."""
    first = build(tmp_path / "first")
    compiles.clear()
    return first


def test_unchanged_inputs_start_no_compiler(warm, compiles, tmp_path):
    again = build(tmp_path / "again")
    assert compiles == []
    assert again == warm


def test_a_changed_flag_compiles(warm, compiles, tmp_path, monkeypatch):
    monkeypatch.setattr(builder, "COMMON_FLAGS", [*builder.COMMON_FLAGS, "-DEHA_BINARY_CACHE_TEST=1"])
    build(tmp_path / "flag")
    assert len(compiles) == 1 and "-DEHA_BINARY_CACHE_TEST=1" in compiles[0]


def test_a_changed_source_compiles(warm, compiles, tmp_path, monkeypatch):
    c_dir = tmp_path / "c"
    shutil.copytree(builder.C_DIR, c_dir)
    with open(c_dir / "qft_controller.c", "a", encoding="utf-8") as f:
        f.write("\n/* a changed source */\n")
    monkeypatch.setattr(builder, "C_DIR", c_dir)
    build(tmp_path / "source")
    assert len(compiles) == 1


def test_another_compiler_version_compiles(warm, compiles, tmp_path, monkeypatch):
    monkeypatch.setattr(builder, "compiler_identity", lambda cmd: "zig 0.0.0-binary-cache-test")
    build(tmp_path / "compiler")
    assert len(compiles) == 1


def test_the_key_names_target_and_sanitizer():
    files = {"a.c": b"int a;"}
    keys = {builder.binary_key(files, ["a.c"], "a.so", ["cc"], p, s)
            for p in ("linux64", "aarch64-linux") for s in (False, True)}
    assert len(keys) == 4
    assert builder.binary_key({"a.c": b"int b;"}, ["a.c"], "a.so", ["cc"], "linux64") not in keys
