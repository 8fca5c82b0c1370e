"""The platforms of the native FMUs (fmu_build/native/toolchain.py): every binary is for its
platform (format, architecture, C library, exported FMI functions), read with lief,
which parses ELF, PE and Mach-O alike. The macOS binaries cannot run on this machine:
this header, architecture and export check is all the testing they get here. The FMI 3.0
FMUs carry the same platforms in the folders of their FMI 3.0 platform tuples.
``--platforms`` selects, the cache tells the platform sets apart, ``env`` reports the
toolchain, and ``--cc`` builds this machine's binary with a system compiler."""
from __future__ import annotations

import re
import zipfile
from pathlib import Path

import fmpy
import lief
import pytest
from fmpy import read_model_description

from fmu_build import builtin, native
from fmu_build.__main__ import main
from fmu_build.native import toolchain
from tests.system import require

from .host import unpack

HEADERS = Path(fmpy.__file__).resolve().parent / "c-code"
GLIBC_BASELINE = (2, 17)
#: The name of an FMI 2.0 or 3.0 function.
FMI_FUNCTION = re.compile(r"fmi[23][A-Z]")


def cs_functions(model_exchange: bool = False) -> set[str]:
    """The FMI 2.0 functions an FMU exports: every function of the standard's header but
    those of its Model Exchange section, which an FMU with Model Exchange adds."""
    text = (HEADERS / "fmi2Functions.h").read_text()
    every = set(re.findall(r"#define (fmi2\w+)\s+fmi2FullName", text))
    me_start = text.rindex("Functions for FMI2 for Model Exchange")
    me_end = text.rindex("Functions for FMI2 for Co-Simulation")
    me = set(re.findall(r"\b(fmi2\w+)TYPE\s+fmi2\w+;", text[me_start:me_end]))
    assert len(every) == 44 and len(me) == 10, (len(every), len(me))
    return every if model_exchange else every - me


def fmi3_functions() -> set[str]:
    """The FMI 3.0 functions an FMI 3.0 FMU exports: every function of the standard's
    header (FMI 3.0 section 2.2: all of them, whatever interfaces the FMU offers)."""
    every = set(re.findall(r"#define (fmi3\w+)\s+fmi3FullName", (HEADERS / "fmi3Functions.h").read_text()))
    assert len(every) == 75, len(every)
    return every


def exported_functions(folder: Path) -> set[str]:
    """The FMI functions the binaries of the unpacked FMU ``folder`` must export, from
    its model description's FMI version. The one FMI 2.0 adapter (fmi2_layer.c) carries
    the Model Exchange functions in every FMU; where the model description declares no
    <ModelExchange> (no states) the core refuses a Model Exchange instance."""
    md = read_model_description(str(folder))
    if md.fmiVersion.startswith("3."):
        return fmi3_functions()
    return cs_functions(model_exchange=True)


def _elf(path: Path, arch) -> set[str]:
    elf = lief.ELF.parse(str(path))
    assert elf is not None and elf.header.file_type == lief.ELF.Header.FILE_TYPE.DYN, path
    assert elf.header.machine_type == arch, (path, elf.header.machine_type)
    assert {str(lib) for lib in elf.libraries} <= {"libc.so.6", "libm.so.6"}, elf.libraries
    for s in elf.dynamic_symbols:
        if s.shndx == 0 and s.name and s.has_version and s.symbol_version.has_auxiliary_version:
            version = str(s.symbol_version.symbol_version_auxiliary)
            assert version.startswith("GLIBC_"), (s.name, version)
            assert tuple(int(x) for x in version[6:].split(".")) <= GLIBC_BASELINE, (path, s.name, version)
    return {s.name for s in elf.exported_symbols if FMI_FUNCTION.match(s.name)}


def _pe(path: Path) -> set[str]:
    pe = lief.PE.parse(str(path))
    assert pe is not None and pe.header.machine == lief.PE.Header.MACHINE_TYPES.AMD64, path
    assert pe.header.has_characteristic(lief.PE.Header.CHARACTERISTICS.DLL), path
    imports = {i.name for i in pe.imports}
    assert all(n == "KERNEL32.dll" or n.lower().startswith("api-ms-win-crt-") for n in imports), imports
    return {e.name for e in pe.get_export().entries if FMI_FUNCTION.match(e.name)}


def _macho(path: Path, cpu) -> set[str]:
    fat = lief.MachO.parse(str(path))
    assert fat is not None and fat.size == 1, path
    m = fat.at(0)
    assert m.header.cpu_type == cpu, m.header.cpu_type
    assert m.header.file_type == lief.MachO.Header.FILE_TYPE.DYLIB, m.header.file_type
    assert [lib.name for lib in m.libraries] == [f"@rpath/{path.name}", "/usr/lib/libSystem.B.dylib"], \
        [lib.name for lib in m.libraries]  # its own install name first
    return {s.name[1:] for s in m.exported_symbols if FMI_FUNCTION.match(s.name[1:])}  # C names carry a "_"


INSPECT = {"linux64": lambda p: _elf(p, lief.ELF.ARCH.X86_64),
           "aarch64-linux": lambda p: _elf(p, lief.ELF.ARCH.AARCH64),
           "win64": _pe, "darwin64": lambda p: _macho(p, lief.MachO.Header.CPU_TYPE.X86_64),
           "aarch64-darwin": lambda p: _macho(p, lief.MachO.Header.CPU_TYPE.ARM64)}


@pytest.fixture(scope="module")
def unpacked3(native_cache, tmp_path_factory) -> dict:
    """{"EHA": folder, ...}: the FMI 3.0 native FMUs extracted."""
    root = tmp_path_factory.mktemp("fmi3_unpacked")
    return {name: unpack(builtin.fmu_path(name, cache_dir=native_cache, backend="native", fmi_version=3),
                         root / name) for name in builtin.NAMES}


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_every_platform_binary_is_for_its_platform(fmi_version, request):
    """Each FMU carries every platform of the table by default, in the folders of its FMI
    version; each binary has its platform's format and architecture, links only the C
    library (glibc <= 2.17 on Linux) and exports exactly the FMI functions of its version
    (``exported_functions``)."""
    assert set(INSPECT) == set(native.PLATFORMS) == set(native.DEFAULT_PLATFORMS)
    unpacked = request.getfixturevalue("unpacked" if fmi_version == 2 else "unpacked3")
    folders = {p.folder_for(fmi_version) for p in native.PLATFORMS.values()}
    assert len(folders) == len(native.PLATFORMS)
    for name, folder in unpacked.items():
        wanted = exported_functions(folder)
        assert sorted(p.name for p in (folder / "binaries").iterdir()) == sorted(folders)
        for platform, inspect in INSPECT.items():
            plat = native.PLATFORMS[platform]
            files = list((folder / "binaries" / plat.folder_for(fmi_version)).iterdir())
            assert [f.name for f in files] == [f"{name}{plat.suffix}"], files  # no import library, no .pdb
            assert inspect(files[0]) == wanted, (name, platform)
            data = files[0].read_bytes()
            assert b"eha_native_" not in data and b"native-sources" not in data, "a build path in the binary"


def _members(fmu) -> dict[str, bytes]:
    """The files of an FMU (the model description without its generation time)."""
    with zipfile.ZipFile(fmu) as zf:
        out = {n: zf.read(n) for n in zf.namelist()}
    out["modelDescription.xml"] = re.sub(rb'generationDateAndTime="[^"]*"', b"", out["modelDescription.xml"])
    return out


def test_platforms_select_and_change_nothing_else(native_fmus, tmp_path):
    one = native.build_builtin("EHA", tmp_path, platforms=["linux64"])
    small, full = _members(one), _members(native_fmus["EHA"])
    assert [n for n in small if n.startswith("binaries/")] == ["binaries/linux64/EHA.so"]
    same = [n for n in full if not n.startswith("binaries/")]
    assert same and all(small[n] == full[n] for n in same)  # modelDescription.xml and sources/
    assert small["binaries/linux64/EHA.so"] == full["binaries/linux64/EHA.so"]


def test_cache_is_keyed_by_platform(native_cache, native_fmus):
    keys = {native.source_key("EHA", "plant", platforms=p) for p in (None, ["linux64"], ["linux64", "win64"])}
    assert len(keys) == 3
    assert native.source_key("EHA", "plant", platforms=["win64", "linux64"]) == \
        native.source_key("EHA", "plant", platforms=["linux64", "win64"])
    one = builtin.fmu_path("EHA", cache_dir=native_cache, backend="native", platforms=["linux64"])
    assert one.parent != native_fmus["EHA"].parent
    assert builtin.fmu_path("EHA", cache_dir=native_cache, backend="native") == native_fmus["EHA"]


@pytest.mark.parametrize("args, message", [
    (["--backend", "native", "--platforms", "mars"],
     "unknown platform 'mars'; valid platforms: linux64, win64, darwin64, aarch64-linux, aarch64-darwin"),
    (["--backend", "native", "--platforms", ","], "--platforms: empty list"),
    (["--platforms", "linux64", "--backend", "python"], "--platforms applies to --backend native only"),
    (["--cc", "no-such-cc"], "--cc applies to --backend native only"),
    (["--cc", "no-such-cc", "--backend", "native"], "--cc: compiler 'no-such-cc' not found"),
])
def test_platform_options_are_checked_first(tmp_path, capsys, args, message):
    out = tmp_path / "out"
    assert main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not list(out.glob("*.fmu"))


def test_env_reports_the_toolchain(capsys, monkeypatch):
    monkeypatch.delenv("CC", raising=False)
    assert toolchain.is_zig(native.find_compiler())  # zig's cc is the default compiler
    assert main(["env"]) == 0
    text = capsys.readouterr().out
    assert f"zig {toolchain.zig_version()}" in text and toolchain.zig_version() == "0.17.1"
    for name, plat in native.PLATFORMS.items():
        line = rf"^  {re.escape(name)} +zig 0\.17\.1, -target {re.escape(plat.zig_target)}$"
        assert re.search(line, text, re.M), text
    assert "LD_PRELOAD" in text  # the pythonfmu part follows


def test_cc_builds_this_machines_binary_with_a_system_compiler(tmp_path):
    gcc = require("gcc", "gcc", "a system compiler for --cc")
    assert main(["--backend", "native", "--cc", gcc, "--platforms", "linux64,win64", "--out", str(tmp_path)]) == 0
    members = _members(tmp_path / "EHA.fmu")
    so = tmp_path / "EHA.so"
    so.write_bytes(members["binaries/linux64/EHA.so"])
    comment = bytes(lief.ELF.parse(str(so)).get_section(".comment").content)
    assert b"GCC:" in comment, comment  # gcc built linux64 ...
    dll = tmp_path / "EHA.dll"
    dll.write_bytes(members["binaries/win64/EHA.dll"])
    assert _pe(dll) == cs_functions(model_exchange=True)  # ... and zig win64
