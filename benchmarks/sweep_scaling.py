"""Sweep scaling: the same 16-run sweep on 1 worker and on all cores, side by side.

    python benchmarks/sweep_scaling.py [--stop-time S] [--workers N] [--keep DIR]

The sweep is the Fig 11 base scenario (``scenarios/fig11_base_ftc.toml``) over a 2^4
grid (step 50/150 mm, m_L 0/300 kg, k 0/130 kN/m, K_i end value 0/2.4e-11), shortened
to ``--stop-time`` seconds (20 s by default, as in Fig 11), run through the command
line (``python -m cosim.sweep``) as a user runs it, so that the wall times include
starting the sweep and its launchers. Alternates 1 worker and
``--workers`` (default all cores) ``--repeat`` times, keeps the best wall time of each,
and prints the speedup (target >= 1.8x on 2 cores) and the per-run overhead: sweep wall
time x workers / runs minus the master's own ``simulate()`` time per run
(``metrics.wall_time_s`` of its summary), split into what the run's process adds
(loading the scenario, writing results.csv) and what launching and collecting adds.
Other jobs on the machine share the cores: compare only numbers of one invocation.

For scale it also measures the machine's own ceiling: the same pure-Python CPU loop
in 1 process and in N processes at once (no I/O, nothing shared), whose speedup is
the best any process-parallel sweep can reach on these cores (virtual CPUs that share
a physical core or its caches give well under N).
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from cosim.sweep_exec import default_workers

ROOT = Path(__file__).resolve().parents[1]

SWEEP = """
base = "{base}"
name = "scaling16"
[set]
"experiment.stop_time" = {stop}
"output.plot" = false
[dimension.step]
target = "signal.ref.amplitude"
values = [0.05, 0.15]
[dimension.m_L]
target = "fmu.plant.parameters.m_L"
values = [0.0, 300.0]
[dimension.k]
target = "fmu.plant.parameters.k"
values = [0.0, 130e3]
[dimension.K_i]
target = "signal.leak.end_value"
values = [0.0, 2.4e-11]
"""


def master_time(row: dict) -> float | None:
    value = row.get("metric.wall_time_s")
    return float(value) if value else None


def one(sweep: Path, out: Path, workers: int) -> tuple[float, list[dict]]:
    """One sweep through the command line, as a user runs it; its wall time and rows."""
    shutil.rmtree(out, ignore_errors=True)
    cmd = [sys.executable, "-m", "cosim.sweep", str(sweep), "-o", str(out), "-j", str(workers), "-q", "--no-figures"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").is_file() else None
    if proc.returncode not in (0, 1) or summary is None or summary["errored"]:
        raise SystemExit(f"sweep failed ({proc.returncode}): {proc.stderr.strip()[-500:]}")
    with open(out / "runs.csv", newline="") as fh:
        return wall, list(csv.DictReader(fh))


_BURN = "import time\nt = time.perf_counter()\nx = 0\nfor i in range(6_000_000):\n    x += i * i\n"


def cpu_ceiling(workers: int, repeat: int = 3) -> float:
    """Speedup of ``workers`` independent CPU-bound processes over one, best of ``repeat``."""
    def batch(n: int) -> float:
        t0 = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", _BURN]) for _ in range(n)]
        for p in procs:
            p.wait()
        return time.perf_counter() - t0

    one_ = min(batch(1) for _ in range(repeat))
    many = min(batch(workers) for _ in range(repeat))
    return workers * one_ / many


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stop-time", type=float, default=20.0, help="seconds simulated per run (default 20, as in Fig 11)")
    ap.add_argument("--workers", type=int, default=default_workers(), help="the parallel side (default all cores)")
    ap.add_argument("--repeat", type=int, default=2, help="alternate 1 and N workers this many times, keep the best")
    ap.add_argument("--keep", help="keep the results under this directory")
    args = ap.parse_args()
    tmp = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="sweep_scaling-"))
    tmp.mkdir(parents=True, exist_ok=True)
    sweep = tmp / "scaling16.toml"
    base = ROOT / "scenarios" / "fig11_base_ftc.toml"
    sweep.write_text(SWEEP.format(base=base.as_posix(), stop=args.stop_time), encoding="utf-8")
    try:
        print(f"16 runs of {args.stop_time:g} s simulated; {default_workers()} cores; "
              f"load average {os.getloadavg()[0]:.2f} before")
        best: dict[int, tuple] = {}
        for rep in range(args.repeat):
            for workers in (1, args.workers):
                wall, rows = one(sweep, tmp / f"w{workers}", workers)
                own = [x for x in (master_time(r) for r in rows) if x is not None]
                child = [float(r["process_wall_time"]) for r in rows if r.get("process_wall_time")]
                mean_own = sum(own) / len(own) if own else float("nan")
                mean_child = sum(child) / len(child)
                per_run = wall * workers / len(rows)
                print(
                    f"  workers={workers}: sweep {wall:6.2f} s; per run: master {mean_own:.3f} s, "
                    f"its process {mean_child:.3f} s, sweep x workers / runs {per_run:.3f} s"
                )
                if workers not in best or wall < best[workers][0]:
                    best[workers] = (wall, mean_own, mean_child, per_run)
        for workers, (wall, own, child, per_run) in best.items():
            print(
                f"workers={workers}: best sweep {wall:6.2f} s; overhead per run beyond the master's "
                f"simulate() {per_run - own:.3f} s (of which loading the scenario and writing results in "
                f"the run's process {child - own:.3f} s, launching and collecting {per_run - child:.3f} s)"
            )
        speedup = best[1][0] / best[args.workers][0]
        ceiling = cpu_ceiling(args.workers)
        print(f"speedup {speedup:.2f}x on {args.workers} workers (target >= 1.8x on 2 cores)")
        print(f"machine ceiling: {args.workers} independent CPU-bound processes run {ceiling:.2f}x "
              f"as fast as one; the sweep reaches {speedup / ceiling:.0%} of it")
        print(f"load average after: {os.getloadavg()[0]:.2f} (other jobs on the machine skew both sides)")
    finally:
        if not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
