"""Peak memory of a long native run against its number of communication steps.

    python benchmarks/memory.py [--max-steps 1e8] [--set KEY=VALUE ...]

Runs ``eha-run scenarios/fig10_ftc_leak.toml --backend native`` at h = 1 ms for 1e5,
1e6, 1e7 and 1e8 communication steps (stop 100 s .. 1e5 s), recording every 1 s, no
checks and no plots, each in a child process, and prints its peak resident set size
(``ru_maxrss`` of the child) against the steps. The master keeps only the recorded
rows: signals are evaluated a chunk of steps at a time, so memory for unrecorded steps
is O(chunk), and the rows kept go to results.csv as each chunk completes. Targets:

- the 1e8-step run peaks at no more than 300 MB;
- the 1e7-step run's peak exceeds the 1e5-step run's by at most 10 % plus its
  recorded bytes (rows x recorded values x 8 bytes).

Exits 1 when a target is missed (or a run fails).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "fig10_ftc_leak.toml"
H = 1e-3  # s, the scenario's step
INTERVAL = 1.0  # s
STEPS = (10**5, 10**6, 10**7, 10**8)
LIMIT_1E8 = 300e6  # bytes


def peak_rss(steps: int, overrides=()) -> tuple[int, float]:
    """Run ``steps`` communication steps in a child (``--set`` each of ``overrides``);
    returns (exit code, peak RSS [bytes])."""
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "cosim.run", str(SCENARIO), "--backend", "native", "-q",
               "--stop-time", repr(steps * H), "--output-interval", repr(INTERVAL),
               "--set", "output.plot=false", "--set", "check=[]", "-o", out]
        cmd += [a for o in overrides for a in ("--set", o)]
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL)
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
    return proc.returncode, usage.ru_maxrss * 1024.0  # Linux: kilobytes


def recorded_values() -> int:
    """Values per recorded row: time and the scenario's ``[output] variables``."""
    from cosim.scenario import load

    return 1 + len(load(SCENARIO, {"check": []}, backend="native").output.variables)


def recorded_bytes(steps: int, values: int) -> float:
    """Bytes of the recorded values of a run of ``steps`` steps, ``values`` per row."""
    rows = int(round(steps * H / INTERVAL)) + 1
    return rows * values * 8.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--max-steps", type=float, default=1e8, help="largest run (default 1e8)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="passed to each run (e.g. fmu.plant.source=EHA.fmu, FMUs built elsewhere)")
    args = ap.parse_args(argv)
    rss, failed = {}, []
    values = recorded_values()
    print(f"{'steps':>12s} {'stop [s]':>10s} {'peak RSS [MB]':>14s} {'recorded [MB]':>14s}")
    for n in (s for s in STEPS if s <= args.max_steps):
        code, peak = peak_rss(n, args.set)
        if code != 0:
            failed.append(f"the {n:.0e}-step run exited {code}")
        rss[n] = peak
        print(f"{n:12.0e} {n * H:10g} {peak / 1e6:14.1f} {recorded_bytes(n, values) / 1e6:14.3f}")
    print()
    if 10**8 in rss:
        ok = rss[10**8] <= LIMIT_1E8
        failed += [] if ok else ["1e8-step peak"]
        print(f"1e8-step peak {rss[10**8] / 1e6:.1f} MB (target <= {LIMIT_1E8 / 1e6:.0f} MB: "
              f"{'met' if ok else 'NOT met'})")
    if 10**7 in rss:
        allowed = 0.10 * rss[10**5] + recorded_bytes(10**7, values)
        grow = rss[10**7] - rss[10**5]
        ok = grow <= allowed
        failed += [] if ok else ["1e7 vs 1e5 growth"]
        print(f"1e7 - 1e5 peak {grow / 1e6:.1f} MB (target <= 10 % of the 1e5 peak + recorded bytes = "
              f"{allowed / 1e6:.1f} MB: {'met' if ok else 'NOT met'})")
    if failed:
        print(f"\nmissed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
