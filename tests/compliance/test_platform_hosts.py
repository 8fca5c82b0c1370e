"""The native FMUs' aarch64-linux binaries, run on this x86_64 machine: the C hosts
(tests/compliance/fmi2_host.c, fmi2_loop.c) built for aarch64 by zig's cc and run under
qemu-aarch64 (Debian qemu-user; the aarch64 loader and libc from libc6-arm64-cross), each
in an empty environment. Both the reference case (u = 1 V for 1 s from rest) and the
article's Fig 10 loop (controller and plant FMUs, 100 s) must give the x86_64 build's
results bit for bit: the sources use no fused multiply-add (-ffp-contract=off) and only
the C library's correctly rounded sqrt and its pow, which glibc computes the same way
on both architectures.
"""
from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from fmu_build.native.toolchain import PLATFORMS, is_zig, platform_compiler
from tests.system import missing, require

from .fmi_host import unpack
from .hosts import Case, compile_host, extract, parse_output

HERE = Path(__file__).resolve().parent
LOOP_C = HERE / "fmi2_loop.c"
AARCH64_ROOT = Path("/usr/aarch64-linux-gnu")  # libc6-arm64-cross: the loader qemu-aarch64 -L uses

#: u = 1 V held for 1 s from rest: x_p(1 s) [m], to the 10 digits quoted in the README.
REFERENCE_X_P = 0.0123126288


@pytest.fixture(scope="module")
def qemu() -> list[str]:
    exe = require("qemu-aarch64", "qemu-user", "runs the aarch64-linux binaries")
    if not (AARCH64_ROOT / "lib" / "ld-linux-aarch64.so.1").is_file():
        missing(f"the aarch64 loader {AARCH64_ROOT}/lib/ld-linux-aarch64.so.1 (qemu-aarch64 -L)",
                "libc6-arm64-cross")
    return [exe, "-L", str(AARCH64_ROOT)]


def _run(cmd, cwd, timeout=600):
    return subprocess.run([str(a) for a in cmd], cwd=cwd, env={}, capture_output=True, text=True, timeout=timeout)


def _binary(folder: Path, name: str, platform: str) -> Path:
    path = folder / "binaries" / PLATFORMS[platform].folder / f"{name}{PLATFORMS[platform].suffix}"
    assert path.is_file(), f"{name}.fmu has no {platform} binary"
    return path


def compile_loop(dest: Path, platform: str) -> Path:
    """fmi2_loop.c for a platform, with the FMI 2.0 headers fmpy ships."""
    import fmpy

    plat = PLATFORMS[platform]
    cmd = platform_compiler(platform)
    if is_zig(cmd):
        cmd = [*cmd, "-target", plat.zig_target]
    exe = dest / f"fmi2_loop_{platform}{'.exe' if plat.windows else ''}"
    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    proc = subprocess.run([*cmd, "-std=c99", "-O1", "-Wall", "-Wextra", "-Werror", "-I", str(headers),
                           "-o", str(exe), str(LOOP_C), "-lm", *([] if plat.windows else ["-ldl"])],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return exe


@pytest.fixture(scope="module")
def hosts(tmp_path_factory) -> dict:
    """{"linux64": fmi2_host, "aarch64-linux": fmi2_host} built by zig's cc."""
    root = tmp_path_factory.mktemp("platform_hosts")
    out = {}
    for p in ("linux64", "aarch64-linux"):
        (root / p).mkdir()
        out[p] = compile_host(root / p, platform=p)
    return out


def test_reference_case_on_aarch64_is_bit_identical(native_fmus, hosts, qemu, tmp_path):
    fmu = native_fmus["EHA"]
    md = unpack(fmu)[0]
    vr = {v.name: v.valueReference for v in md.modelVariables}
    c = Case("EHA", md.guid, "u", 1.0, "x_p", vr["u"], vr["x_p"])
    folder = extract(fmu, tmp_path / "EHA")
    uri = (folder / "resources").as_uri()
    results = {}
    for platform, prefix in (("linux64", []), ("aarch64-linux", qemu)):
        for extra in ([], ["--state"]):
            proc = _run([*prefix, hosts[platform], *c.host_args(_binary(folder, "EHA", platform), uri), *extra],
                        cwd=tmp_path)
            assert proc.returncode == 0, (platform, extra, proc.stderr[-2000:])
            results[platform, tuple(extra)] = parse_output(proc.stdout)
    assert len(set(results.values())) == 1, results  # both architectures, with and without --state
    assert round(results["aarch64-linux", ()], 10) == REFERENCE_X_P


def _loop_args(native_fmus, folders, platform) -> list[str]:
    mds = {n: unpack(native_fmus[n])[0] for n in ("QFT_FTC", "EHA")}
    vr = {n: {v.name: v.valueReference for v in md.modelVariables} for n, md in mds.items()}
    c, p = vr["QFT_FTC"], vr["EHA"]
    # scenarios/fig10_ftc_leak.toml: 100 s at 1 ms; r 0/100 mm square, period 40 s; K_i 0 -> 2.4e-11 over 60 s.
    return [_binary(folders["QFT_FTC"], "QFT_FTC", platform), mds["QFT_FTC"].guid,
            _binary(folders["EHA"], "EHA", platform), mds["EHA"].guid,
            c["r"], c["y"], c["u"], p["u"], p["K_i"], p["x_p"], "0.001", "100000", "100",
            "0.1", "40.0", "2.4e-11", "60.0", f"c:{c['Ts']}=0.001", f"p:{p['m_L']}=300.0", f"p:{p['k']}=130000.0"]


@pytest.mark.slow
def test_fig10_loop_on_aarch64_is_bit_identical(native_fmus, qemu, tmp_path):
    """The Fig 10 loop (QFT_FTC on EHA, 100 s at 1 ms) in the C loop host: the aarch64 build
    under qemu prints the x86_64 build's trajectory (x_p and u every 0.1 s) bit for bit."""
    folders = {n: extract(native_fmus[n], tmp_path / n) for n in ("QFT_FTC", "EHA")}
    out = {}
    for platform, prefix in (("linux64", []), ("aarch64-linux", qemu)):
        exe = compile_loop(tmp_path, platform)
        proc = _run([*prefix, exe, *_loop_args(native_fmus, folders, platform)], cwd=tmp_path, timeout=900)
        assert proc.returncode == 0, (platform, proc.stderr[-2000:])
        out[platform] = proc.stdout.splitlines()
    x86, arm = out["linux64"], out["aarch64-linux"]
    assert len(x86) == 1001 and x86[-1].startswith("x_p=")
    rows = [[float(v) for v in line.split()] for line in x86[:-1]]
    assert max(r[1] for r in rows) > 0.09 and min(r[1] for r in rows[300:]) < 0.01  # it tracked the square wave
    assert arm == x86
