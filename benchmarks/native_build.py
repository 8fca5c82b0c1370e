"""Time of ``python -m fmu_build --backend native --out DIR``: every platform against
linux64 alone (target: warm, every platform at most 2x linux64 alone).

    python benchmarks/native_build.py [--repeat 5] [--no-cold]

- cold: every platform once with an empty zig cache (``ZIG_GLOBAL_CACHE_DIR`` a fresh
  folder: zig builds each target's C library first, mingw's for win64 the longest);
- warm: the two commands alternated ``--repeat`` times on that cache, medians of the
  CPU time (user + system of the command and its compilers) and of the wall time.

Each command runs in a fresh process with a fresh ``--out`` folder and its own FMU cache
(``EHA_FMU_CACHE``, shared by the runs: it holds the builder's binary cache, filled by
the cold build or, with ``--no-cold``, by one build first, so a warm build starts no
compiler, and the hashed source folders zig's own cache needs). Exit code 1 when the
warm CPU ratio misses the target.
"""
from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET = 2.0  # warm, every platform / linux64 alone, CPU time


def run(out: Path, env: dict, platforms: str | None) -> tuple[float, float]:
    """One build; (wall, CPU) seconds, CPU of the child processes."""
    shutil.rmtree(out, ignore_errors=True)
    cmd = [sys.executable, "-m", "fmu_build", "--backend", "native", "--out", str(out)]
    if platforms:
        cmd += ["--platforms", platforms]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=ROOT, env=env, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--no-cold", action="store_true", help="skip the cold build (use zig's own cache)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="native_build_bench_") as tmp:
        tmp = Path(tmp)
        env = {**os.environ, "EHA_FMU_CACHE": str(tmp / "fmu-cache")}
        if not args.no_cold:
            env["ZIG_GLOBAL_CACHE_DIR"] = str(tmp / "zig-cache")
            wall, cpu = run(tmp / "out", env, None)
            print(f"cold, every platform:   wall {wall:7.1f} s   CPU {cpu:7.1f} s  (empty zig cache)")
        else:
            run(tmp / "out", env, None)  # fills this run's binary cache
        times = {"every platform": [], "linux64 alone": []}
        for _ in range(args.repeat):
            times["every platform"].append(run(tmp / "out", env, None))
            times["linux64 alone"].append(run(tmp / "out", env, "linux64"))
    med = {k: (statistics.median(w for w, _ in v), statistics.median(c for _, c in v)) for k, v in times.items()}
    for k, (wall, cpu) in med.items():
        print(f"warm, {k + ':':<17} wall {wall:7.2f} s   CPU {cpu:7.2f} s  (median of {args.repeat})")
    ratio = med["every platform"][1] / med["linux64 alone"][1]
    wall_ratio = med["every platform"][0] / med["linux64 alone"][0]
    ok = ratio <= TARGET
    print(f"warm every platform / linux64 alone: CPU {ratio:.2f}x (target <= {TARGET}x: "
          f"{'met' if ok else 'MISSED'}), wall {wall_ratio:.2f}x")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
