"""Sweep scaling: the same 16-run sweep on 1 worker and on all cores, side by side.

    python benchmarks/sweep_scaling.py [--stop-time S] [--workers N] [--repeat R] [--keep DIR]
        [--backends]

The sweep is the Fig 11 base scenario (``scenarios/fig11_base_ftc.toml``) over a 2^4
grid (step 50/150 mm, m_L 0/300 kg, k 0/130 kN/m, K_i end value 0/2.4e-11), shortened
to ``--stop-time`` seconds (20 s by default, as in Fig 11), run through the command
line (``python -m cosim.sweep``) as a user runs it, so that the wall times include
starting the sweep and its process pool. Each repetition runs, one after the other,
the machine's own ceiling (below; two alternated pairs of 1 and N processes), the
sweep on 1 worker, on ``--workers`` (default all cores), and the ceiling again (two
more pairs); the medians over ``--repeat`` repetitions (default 5) are reported.

Figures:

* per-run overhead: the wall time of a run as the pool sees it (from its start in a
  worker until its result is collected, ``run_wall_s`` of the sweep summary) minus
  the master's own ``simulate()`` time (``metrics.phases.step``, or ``metrics.wall_time_s``,
  of the run's summary),
  split into the run's process (loading the scenario, instantiating, checks, writing
  results) and launching/collecting. Target <= 0.1 s. Both sides of each difference
  are wall times of the same run on the same clock, so load from other jobs inflates
  them alike. Beside them, in CPU time: the whole process tree per run (getrusage of
  the children) minus the master's ``simulate()`` alone (the same runs simulated one
  after the other in the benchmark's process), which shares the fixed costs out over
  the runs.
* fixed cost: sweep wall time minus the runs' pool wall times / workers (starting the
  command and the pool's server and workers, preparing the base scenario, the table
  and summary).
* speedup: 1-worker wall / N-worker wall, against the machine's ceiling: the same
  pure-Python CPU loop in 1 process and in N processes at once (no I/O, nothing
  shared), the best any process-parallel sweep can reach on these cores. Each
  repetition's speedup is divided by the ceiling measured around it (the median of
  its four pairs): other jobs on the machine come and go, and a sweep is compared
  with the cores as they were while it ran. Target: the median over the repetitions
  reaches >= 95 %.

``--backends`` adds the Fig 11 FTC sweep (``scenarios/fig11_ftc_sweep.toml``, its first
``--backend-runs`` runs, all 243 by default, Table 1 samples included) on native against
pythonfmu FMUs: the same sweep with ``[set]`` overrides of the two FMU sources to the
files ``fmu_build.builtin.fmu_path(name, backend=...)`` builds, 1 worker, alternated;
CPU time of the whole process tree (target: native >= 10x less) and wall time. Per
backend it prints the per-run ``simulate()`` time (CPU, the same runs simulated one after
the other in the benchmark's process) and two figures beyond it:

* the per-run overhead, judged (<= 0.01 s native, <= 0.1 s pythonfmu): the wall time
  of a run as the pool sees it (from its start in its worker until its result is in
  the sweep's process) minus the master's ``simulate()`` (its ``step`` phase) in the
  same run, split into the run's process (loading, checks, writing results) and
  launching/collecting, as for the 16-run sweep above: what one more run costs the
  sweep beyond its simulation;
* beside it, the CPU of the whole process tree per run minus ``simulate()``: the
  runner's own share in its worker (its ``process_cpu_time`` minus ``simulate()``) and
  the sweep's fixed cost (the command, the pool's server and workers, the table,
  shared out over the runs), also given per sweep, split into the sweep's own process
  and the pool's server with its workers beyond the runs. No target: two interpreters
  start and import numpy, scipy.signal (the envelope check), fmpy and pyarrow once
  per sweep, 3-5 s of CPU as the machine goes, 0.013-0.02 s a run of 243.

The process tree is counted whole on Linux: the benchmark reaps the sweep's orphaned
descendants (``PR_SET_CHILD_SUBREAPER``), the pool's server among them. Other jobs on
the machine share the cores: compare only numbers of one invocation. The last table
gives every target's verdict; the exit status is 1 when one of them is missed.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from cosim.sweep.execute import default_workers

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
    """The master's own ``simulate()`` wall time [s] of a run: the "step" phase of its
    summary where the master times its phases, else its ``wall_time_s``."""
    value = row.get("metric.phases.step") or row.get("metric.wall_time_s")
    return float(value) if value else None


def _subreaper() -> bool:
    """Linux: make this process the reaper of its orphaned descendants (the sweep's pool
    server outlives the sweep's own process for a moment, and is nobody's child then),
    so that their CPU time reaches ``RUSAGE_CHILDREN``; False where that is not possible."""
    try:
        import ctypes

        return ctypes.CDLL(None, use_errno=True).prctl(36, 1, 0, 0, 0) == 0  # PR_SET_CHILD_SUBREAPER
    except (OSError, AttributeError):
        return False


SUBREAPER = _subreaper()


def _reap() -> None:
    """Wait for every descendant left (the orphans this process reaps)."""
    while True:
        try:
            os.waitpid(-1, 0)
        except ChildProcessError:
            return


def _tree_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def one(sweep: Path, out: Path, workers: int, extra=()) -> dict:
    """One sweep through the command line, as a user runs it: its wall and CPU time,
    summary and rows."""
    shutil.rmtree(out, ignore_errors=True)
    cmd = [sys.executable, "-m", "cosim.sweep", str(sweep), "-o", str(out), "-j", str(workers), "-q", "--no-figures",
           *extra]
    c0 = _tree_cpu()
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    c1 = _tree_cpu()  # the sweep's process, with the children it waited for
    _reap()  # its orphans: the pool's server, which waited for its workers
    cpu = _tree_cpu() - c0
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").is_file() else None
    if proc.returncode not in (0, 1) or summary is None or summary["errored"]:
        raise SystemExit(f"sweep failed ({proc.returncode}): {proc.stderr.strip()[-500:]}")
    with open(out / "runs.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    own = [x for x in (master_time(r) for r in rows) if x is not None]
    child = [float(r["process_wall_time"]) for r in rows if r.get("process_wall_time")]
    pool = summary["run_wall_s"]
    return {
        "wall": wall,
        "cpu_per_run": cpu / len(rows),
        "parent_cpu": c1 - c0,
        "pool_cpu": cpu - (c1 - c0),
        "master": statistics.fmean(own),
        "process": statistics.fmean(child) - statistics.fmean(own),
        "launch": pool - statistics.fmean(child),
        "overhead": pool - statistics.fmean(own),
        "fixed": wall - pool * len(rows) / workers,
        "rows": rows,
    }


def master_cpu(sweep: Path, runs: int | None = None, sample: int | None = None) -> float:
    """Mean CPU time [s] of the master's ``simulate()`` alone over the sweep's first
    ``runs`` runs (or ``sample`` of them, evenly spread: runs differ in cost), run here
    in this process one after the other (scenario loaded outside the timing)."""
    from cosim.master import simulate
    from cosim.scenario import load
    from cosim.sweep.spec import load_sweep

    spec = load_sweep(sweep)
    todo = spec.runs()[:runs]
    if sample is not None and len(todo) > sample:
        todo = [todo[round(i * (len(todo) - 1) / (sample - 1))] for i in range(sample)]
    total = 0.0
    for run in todo:
        sc = load(spec.base, overrides=dict(run.overrides))
        c0 = time.process_time()
        simulate(sc)
        total += time.process_time() - c0
    return total / len(todo)


_BURN = "import time\nt = time.perf_counter()\nx = 0\nfor i in range(6_000_000):\n    x += i * i\n"


def burn(n: int) -> float:
    """Wall time of ``n`` independent CPU-bound processes started at once."""
    t0 = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, "-c", _BURN]) for _ in range(n)]
    for p in procs:
        p.wait()
    return time.perf_counter() - t0


def ceiling_times(n: int, k: int = 2) -> tuple[list[float], list[float]]:
    """``k`` alternated ``burn(1)`` and ``burn(n)`` wall times [s]: one burn is about half
    a second, short enough for another job's burst to skew a single pair."""
    ones, many = [], []
    for _ in range(k):
        ones.append(burn(1))
        many.append(burn(n))
    return ones, many


def fig11_with_sources(tmp: Path, backend: str, stop: float) -> Path:
    """The shipped Fig 11 FTC sweep file with its built-in FMUs replaced by the FMU
    files of ``backend`` (``[set]`` overrides of the sources, so that only the FMUs
    differ) and runs of ``stop`` seconds."""
    from fmu_build.builtin import fmu_path

    text = (ROOT / "scenarios" / "fig11_ftc_sweep.toml").read_text(encoding="utf-8")
    base = (ROOT / "scenarios" / "fig11_base_ftc.toml").as_posix()
    sources = "\n".join(
        f'"fmu.{inst}.source" = "{fmu_path(name, backend=backend).as_posix()}"'
        for inst, name in (("plant", "EHA"), ("ctrl", "QFT_FTC"))
    )
    text = text.replace('base = "fig11_base_ftc.toml"', f'base = "{base}"')
    text = text.replace("[set]\n", f'[set]\n{sources}\n"experiment.stop_time" = {stop!r}\n', 1)
    path = tmp / f"fig11_ftc_{backend}.toml"
    path.write_text(text, encoding="utf-8")
    return path


def run_cpu(out: Path) -> float:
    """Mean CPU time [s] of the runner in its worker (``process_cpu_time`` in the sweep's
    run ledger, ``cosim.sweep.ledger``)."""
    import sqlite3

    from cosim.sweep.ledger import LEDGER

    con = sqlite3.connect(out / LEDGER)
    try:
        cpus = [r[0] for r in con.execute("SELECT process_cpu_time FROM runs WHERE process_cpu_time IS NOT NULL")]
    finally:
        con.close()
    return statistics.fmean(cpus)


def backends(tmp: Path, stop: float, repeat: int, runs: int) -> dict | None:
    """The Fig 11 FTC sweep (its first ``runs`` runs) on native against pythonfmu FMUs,
    1 worker, alternated; medians of the process tree's CPU time, of wall time and of
    the per-run figures (returned, None when there is no native backend)."""
    try:
        from fmu_build.builtin import BACKENDS
    except ImportError:
        BACKENDS = ()
    if "native" not in BACKENDS:
        print("backends: fmu_build has no native backend here; skipped")
        return None
    files = {b: fig11_with_sources(tmp, b, stop) for b in ("python", "native")}
    got: dict[str, list] = {"python": [], "native": []}
    for rep in range(repeat):
        for b in ("python", "native"):
            r = one(files[b], tmp / f"b_{b}", 1, ("--limit", str(runs)))
            r["cpu"], r["run_cpu"] = r["cpu_per_run"] * len(r["rows"]), run_cpu(tmp / f"b_{b}")
            got[b].append(r)
            print(f"  rep {rep + 1}, {b}: sweep {r['wall']:6.2f} s wall, {r['cpu']:6.2f} s CPU of the process tree; "
                  f"per run: simulate() {r['master']:.3f} s wall, overhead beyond it {r['overhead']:.3f} s wall; "
                  f"CPU: tree {r['cpu_per_run']:.3f} s, runner in its worker {r['run_cpu']:.3f} s")
    # simulate() alone, in this process, over 16 of the runs, spread over the sweep
    sim = {b: master_cpu(files[b], runs, 16) for b in files}
    med = {b: {k: statistics.median(r[k] for r in got[b]) for k in ("cpu", "cpu_per_run", "run_cpu", "wall",
                                                                      "master", "overhead", "process", "launch",
                                                                      "parent_cpu", "pool_cpu")} for b in files}
    for b in files:
        m = med[b]
        m["sim_cpu"] = sim[b]
        m["beyond"] = m["cpu_per_run"] - sim[b]
        # the sweep's fixed cost [s]: the tree's CPU but for the runners' own (simulate() included)
        m["fixed"] = m["cpu"] - m["run_cpu"] * runs
        m["pool_fixed"] = m["pool_cpu"] - m["run_cpu"] * runs
        print(f"{b}: per run simulate() {sim[b]:.3f} s CPU ({m['master']:.3f} s wall in the sweep); beyond it "
              f"{m['beyond']:.3f} s CPU: the runner's own {m['run_cpu'] - sim[b]:.3f} s (loading, checks, writing "
              f"results), the sweep's fixed cost {m['fixed'] / runs:.3f} s ({m['fixed']:.2f} s per sweep: its "
              f"process {m['parent_cpu']:.2f} s (command, sampling, validation, ledger, traces, table, report), "
              f"the pool's server and workers beyond the runs {m['pool_fixed']:.2f} s (preload, prepare, workers))")
    cp, cn = med["python"]["cpu"], med["native"]["cpu"]
    print(f"Fig 11 FTC sweep, first {runs} runs of {stop:g} s, 1 worker, medians: pythonfmu {cp:.2f} s CPU "
          f"({med['python']['wall']:.2f} s wall), native {cn:.2f} s CPU ({med['native']['wall']:.2f} s wall): "
          f"native {cp / cn:.1f}x faster in CPU time (target >= 10x), "
          f"{med['python']['wall'] / med['native']['wall']:.1f}x in wall time; "
          f"simulate() alone {sim['python'] / sim['native']:.1f}x")
    return {"med": med, "runs": runs}


def table(scaling: dict | None, back: dict | None, n: int) -> tuple[str, list[str]]:
    """The figures of one invocation against the targets, as a Markdown table, and the
    names of the targets missed."""
    rows = ["| figure (medians) | measured | target | met |", "|---|---|---|---|"]
    missed = []

    def row(name, value, target, ok):
        rows.append(f"| {name} | {value} | {target} | {'-' if ok is None else 'yes' if ok else 'NO'} |")
        if ok is False:
            missed.append(name)

    if back is not None:
        mp, mn = back["med"]["python"], back["med"]["native"]
        row(f"Fig 11 FTC sweep ({back['runs']} runs, 1 worker), pythonfmu / native CPU of the process tree",
            f"{mp['cpu']:.2f} s / {mn['cpu']:.2f} s = **{mp['cpu'] / mn['cpu']:.2f}x** (wall "
            f"{mp['wall'] / mn['wall']:.2f}x; simulate() alone {mp['sim_cpu'] / mn['sim_cpu']:.1f}x)",
            ">= 10x", mp["cpu"] / mn["cpu"] >= 10.0)
        for name, m, target in (("native", mn, 0.01), ("pythonfmu", mp, 0.1)):
            row(f"per-run simulate(), {name} (CPU)", f"{m['sim_cpu']:.3f} s", "-", None)
            row(f"per-run overhead beyond simulate(), {name} (wall, as the pool sees a run)",
                f"**{m['overhead']:.4f} s** (run's process {m['process']:.4f}, launch+collect {m['launch']:.4f})",
                f"<= {target} s", m["overhead"] <= target)
            row(f"per run beyond simulate() with the sweep's fixed cost shared out, {name} (CPU of the process tree)",
                f"{m['beyond']:.3f} s (runner's own {m['run_cpu'] - m['sim_cpu']:.3f}, sweep's fixed cost "
                f"{m['fixed'] / back['runs']:.3f} = {m['fixed']:.2f} s per sweep: its process "
                f"{m['parent_cpu']:.2f}, pool {m['pool_fixed']:.2f})", "-", None)
    if scaling is not None:
        med, speedup, ceiling = scaling["med"], scaling["speedup"], scaling["ceiling"]
        m1 = med[1]
        row("per-run overhead beyond simulate(), 1 worker (wall)",
            f"**{m1['overhead']:.3f} s** (run's process {m1['process']:.3f}, launch+collect {m1['launch']:.3f})",
            "<= 0.1 s", m1["overhead"] <= 0.1)
        if n in med and n != 1:
            mn_ = med[n]
            row(f"per-run overhead beyond simulate(), {n} workers (wall)", f"{mn_['overhead']:.3f} s", "-", None)
            # each repetition is judged against the ceiling measured around it; a low
            # ceiling (other jobs took cores) is said beside the verdict, which stands
            shared = f"; ceiling below {0.75 * n:.2f}x: cores shared with other jobs" if ceiling < 0.75 * n else ""
            reach, ratios = scaling["reach"], scaling["ratios"]
            row(f"{n}-worker speedup / machine ceiling, per repetition (median)",
                f"{speedup:.2f}x / {ceiling:.2f}x; **{reach:.0%}** ({min(ratios):.0%}-{max(ratios):.0%}{shared})",
                ">= 95 %", reach >= 0.95)
        row("fixed cost per sweep, 1 worker (wall)", f"{m1['fixed']:.2f} s", "-", None)
    return "\n".join(rows), missed


def report(scaling: dict | None, back: dict | None, n: int) -> int:
    """Print the table; the exit status: 1 when a target is missed."""
    text, missed = table(scaling, back, n)
    print(text)
    if missed:
        print(f"targets NOT met: {'; '.join(missed)}")
    return 1 if missed else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stop-time", type=float, default=20.0, help="seconds simulated per run (default 20)")
    ap.add_argument("--workers", type=int, default=default_workers(), help="the parallel side (default all cores)")
    ap.add_argument("--repeat", type=int, default=5, help="repetitions of the alternation (default 5); medians")
    ap.add_argument("--keep", help="keep the results under this directory")
    ap.add_argument("--backends", action="store_true", help="also native against pythonfmu FMUs")
    ap.add_argument("--only-backends", action="store_true", help="only native against pythonfmu FMUs")
    ap.add_argument("--backend-runs", type=int, default=243,
                    help="runs of the Fig 11 FTC sweep per backend (default 243, all of them)")
    args = ap.parse_args()
    tmp = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="sweep_scaling-"))
    tmp.mkdir(parents=True, exist_ok=True)
    sweep = tmp / "scaling16.toml"
    base = ROOT / "scenarios" / "fig11_base_ftc.toml"
    sweep.write_text(SWEEP.format(base=base.as_posix(), stop=args.stop_time), encoding="utf-8")
    n = args.workers
    try:
        print(f"16 runs of {args.stop_time:g} s simulated; {default_workers()} cores; "
              f"load average {os.getloadavg()[0]:.2f} before")
        if args.only_backends:
            return report(None, backends(tmp, args.stop_time, args.repeat, args.backend_runs), n)
        res: dict[int, list] = {1: [], n: []}
        ceil, ratio = [], []
        for rep in range(args.repeat):
            # the ceiling around the rep's two sweeps: two alternated pairs before, two after
            pairs = [ceiling_times(n, 2)]
            for workers in (1, n):
                r = one(sweep, tmp / f"w{workers}", workers)
                res[workers].append(r)
                print(f"  rep {rep + 1}, workers={workers}: sweep {r['wall']:6.2f} s; per run: master "
                      f"{r['master']:.3f} s, overhead {r['overhead']:.3f} s (process {r['process']:.3f}, launch "
                      f"{r['launch']:.3f}), CPU of the tree {r['cpu_per_run']:.3f} s; fixed {r['fixed']:.2f} s")
            pairs.append(ceiling_times(n, 2))
            b1 = statistics.median(x for ones, _ in pairs for x in ones)
            bn = statistics.median(x for _, many in pairs for x in many)
            ceil.append(n * b1 / bn)
            ratio.append(res[1][-1]["wall"] / res[n][-1]["wall"] / ceil[-1])
            print(f"  rep {rep + 1}, ceiling: 1 process {b1:.2f} s, {n} at once {bn:.2f} s: {ceil[-1]:.2f}x; "
                  f"the sweep's speedup reaches {ratio[-1]:.0%} of it")
        med = {w: {k: statistics.median(r[k] for r in rs) for k in rs[0] if k != "rows"} for w, rs in res.items()}
        m_cpu = master_cpu(sweep)
        print(f"the master's simulate() alone, in one process: {m_cpu:.3f} s CPU per run")
        print("medians:")
        for w, m in med.items():
            print(f"workers={w}: sweep {m['wall']:6.2f} s; per run: master simulate() {m['master']:.3f} s, "
                  f"overhead beyond it {m['overhead']:.3f} s (target <= 0.1 s; in the run's process "
                  f"{m['process']:.3f} s, launching and collecting {m['launch']:.3f} s); CPU of the process tree "
                  f"{m['cpu_per_run']:.3f} s per run, {m['cpu_per_run'] - m_cpu:.3f} s beyond simulate() with "
                  f"the fixed costs shared out; fixed cost {m['fixed']:.2f} s wall per sweep")
        speedup = statistics.median(a["wall"] / b["wall"] for a, b in zip(res[1], res[n]))
        ceiling = statistics.median(ceil)
        reach = statistics.median(ratio)
        print(f"speedup {speedup:.2f}x on {n} workers; machine ceiling {ceiling:.2f}x "
              f"({n} independent CPU-bound processes against one); per repetition the sweep reaches "
              f"{', '.join(f'{x:.0%}' for x in ratio)} of the ceiling around it, median {reach:.0%} (target >= 95 %)")
        back = backends(tmp, args.stop_time, args.repeat, args.backend_runs) if args.backends else None
        code = report({"med": med, "speedup": speedup, "ceiling": ceiling, "reach": reach, "ratios": ratio}, back, n)
        print(f"load average after: {os.getloadavg()[0]:.2f} (other jobs on the machine skew both sides)")
        return code
    finally:
        if not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
