"""The shipped Fig 11 sweeps: their definition, and reduced versions run through the master.

The reduced sweeps keep the shipped files' base scenarios, Table 1 sampling, columns and
checks and cut the grid to the corners that decide the outcome (150 mm step, the
extreme loads and stiffnesses, full leakage), so that they fit CI.
"""
from __future__ import annotations

import csv
import sys
from pathlib import Path

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from cosim.sweep.spec import load_sweep
from model.params import RANGES

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
SWEEPS = ("fig11_ftc_sweep.toml", "fig11_normal_sweep.toml")
TABLE1 = ("tau_m", "K_m", "C", "m_rod", "f", "K_a", "K_b")


@pytest.mark.parametrize("name", SWEEPS)
def test_shipped_sweeps_cover_fig11_and_table1(name):
    spec = load_sweep(SCENARIOS / name)
    assert spec.n_runs() == len(spec.runs()) == 243
    dims = {d.name: d for d in spec.dimensions}
    assert dims["step"].values == (0.05, 0.10, 0.15)
    assert dims["m_L"].values == (0.0, 150.0, 300.0)
    assert dims["k"].values == (0.0, 65e3, 130e3)
    assert dims["K_i"].values == (0.0, 1.2e-11, 2.4e-11)
    assert dims["K_i"].targets == ("signal.leak.end_value",)
    for p in TABLE1:
        assert dims[p].sampled and dims[p].bounds == RANGES[p], p
        assert dims[p].targets == (f"fmu.plant.parameters.{p}",)
    runs = spec.runs()
    for p in TABLE1:
        lo, hi = RANGES[p]
        assert all(lo <= r.values[p] <= hi for r in runs)


def test_both_sweeps_run_the_same_plants():
    ftc, normal = (load_sweep(SCENARIOS / n).runs() for n in SWEEPS)
    assert [r.values for r in ftc] == [r.values for r in normal]
    base_ftc = tomllib.loads((SCENARIOS / "fig11_base_ftc.toml").read_text())
    base_n = tomllib.loads((SCENARIOS / "fig11_base_normal.toml").read_text())
    assert base_ftc["fmu"]["ctrl"]["source"] == "QFT_FTC" and base_n["fmu"]["ctrl"]["source"] == "QFT_N"
    base_n["fmu"]["ctrl"]["source"] = "QFT_FTC"
    assert base_n == base_ftc  # nothing else differs
    leak = base_ftc["signal"]["leak"]
    assert (leak["kind"], leak["start_value"], leak["t_start"], leak["t_end"]) == ("ramp", 0.0, 0.0, 5.0)
    assert base_ftc["experiment"]["stop_time"] == 20.0
    assert base_ftc["check"][0]["tolerance"] == 1e-3


def reduced(tmp_path, name, grid: dict, n: int = 1) -> Path:
    """The shipped sweep ``name`` with its grid values replaced and ``n`` samples per combo."""
    text = (SCENARIOS / name).read_text()
    data = tomllib.loads(text)
    lines = [f'base = "{(SCENARIOS / data["base"]).as_posix()}"', f'name = "{data["name"]}_reduced"', "[set]"]
    lines += [f"{_toml(k)} = {_toml(v)}" for k, v in data.get("set", {}).items()]
    for dim, table in data["dimension"].items():
        lines.append(f"[dimension.{dim}]")
        table = dict(table)
        if dim in grid:
            table["values"] = grid[dim]
        for k, v in table.items():
            lines.append(f"{k} = {_toml(v)}")
    sample = dict(data["sample"], n=n)
    lines.append("[sample]")
    lines += [f"{k} = {_toml(v)}" for k, v in sample.items()]
    lines.append("[columns]")
    lines += [f"{k} = {_toml(v)}" for k, v in data["columns"].items()]
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def _toml(v):
    if isinstance(v, str):
        return '"' + v + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return repr(v)


def rows_of(out: Path) -> list[dict]:
    with open(out / "runs.csv", newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.slow
def test_reduced_ftc_sweep_inside_envelope_and_leakage_8_6(tmp_path):
    from cosim.sweep import run_sweep

    grid = {"step": [0.15], "m_L": [0.0, 300.0], "k": [0.0, 130e3], "K_i": [2.4e-11]}
    s = run_sweep(reduced(tmp_path, "fig11_ftc_sweep.toml", grid), output=tmp_path / "ftc", progress=False,
                  figures=False)
    rows = rows_of(tmp_path / "ftc")
    assert len(rows) == 4 and s["errored"] == 0
    # every G_FTC run inside the envelope at the 1 mm tolerance
    assert s["passed"] == 4, [(r["run_id"], r["max_violation_mm"]) for r in rows]
    assert all(float(r["max_violation_mm"]) <= 1.0 for r in rows)
    # the largest leakage: 150 mm held against 130 kN/m with no load, 8.6 +- 0.2 L/min
    worst = max(rows, key=lambda r: float(r["max_leak_lpm"]))
    assert (float(worst["m_L"]), float(worst["k"])) == (0.0, 130e3)
    assert float(worst["max_leak_lpm"]) == pytest.approx(8.6, abs=0.2)
    # without stiffness the leak needs no holding pressure: far less flow
    assert all(float(r["max_leak_lpm"]) < 4.0 for r in rows if float(r["k"]) == 0.0)


@pytest.mark.slow
def test_reduced_normal_sweep_fails_with_stiffness_and_leakage(tmp_path):
    from cosim.sweep import run_sweep

    grid = {"step": [0.15], "m_L": [0.0], "k": [0.0, 130e3], "K_i": [0.0, 2.4e-11]}
    s = run_sweep(reduced(tmp_path, "fig11_normal_sweep.toml", grid), output=tmp_path / "n", progress=False,
                  figures=False)
    rows = rows_of(tmp_path / "n")
    assert len(rows) == 4 and s["errored"] == 0
    by = {(float(r["k"]), float(r["K_i"])): r for r in rows}
    # no leakage: G_N inside the envelope (article Figs 7/8), with or without stiffness
    assert by[(0.0, 0.0)]["passed"] == by[(130e3, 0.0)]["passed"] == "1"
    # stiffness and leakage: the type-0 loop settles far short (docs/model.md, section 5: 24-36 mm at 100 mm)
    bad = by[(130e3, 2.4e-11)]
    assert bad["passed"] == "0" and bad["status"] == "check_failed"
    assert float(bad["max_violation_mm"]) > 20.0 and float(bad["final_error_mm"]) < -20.0
    # (k = 0 with leakage also fails, by some 2 mm: gravity M g needs a holding pressure)


def test_bad_target_fails_before_any_run(tmp_path):
    import subprocess

    path = tmp_path / "bad.toml"
    path.write_text(
        f'base = "{(SCENARIOS / "fig11_base_ftc.toml").as_posix()}"\n'
        '[dimension.m]\ntarget = "fmu.plant.parameters.m_LL"\nvalues = [0.0, 150.0]\n'
    )
    proc = subprocess.run([sys.executable, "-m", "cosim.sweep", str(path), "-o", str(tmp_path / "res")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: bad.toml: run 00000-")
    assert "parameters.m_LL: no such variable" in lines[0]
    assert not list((tmp_path / "res" / "runs").glob("*"))


def test_native_runs_on_a_shared_worker_give_the_results_of_fresh_ones(tmp_path, monkeypatch):
    """Native FMUs are instantiated and freed per run in a worker that runs task after
    task: every run's results file is the one a worker of its own writes, to the byte."""
    from cosim.sweep import pool, run_sweep

    grid = {"step": [0.15], "m_L": [0.0, 300.0], "k": [130e3], "K_i": [0.0, 2.4e-11]}
    path = reduced(tmp_path, "fig11_ftc_sweep.toml", grid)
    path.write_text(path.read_text().replace("[set]\n", '[set]\n"experiment.stop_time" = 0.5\n', 1))
    kw = dict(workers=1, progress=False, figures=False, backend="native", keep_runs=True)
    shared = run_sweep(path, output=tmp_path / "shared", **kw)
    seen = []
    real = pool.shares_workers
    monkeypatch.setattr(pool, "shares_workers", lambda tasks, sc: seen.append(real(tasks, sc)) or False)
    fresh = run_sweep(path, output=tmp_path / "fresh", **kw)
    assert seen == [True] and shared["runs"] == fresh["runs"] == 4 and shared["errored"] == 0
    for row in rows_of(tmp_path / "shared"):
        a, b = (tmp_path / out / "runs" / row["run_id"] / "results.csv" for out in ("shared", "fresh"))
        assert a.read_bytes() == b.read_bytes(), row["run_id"]


def _traces(out: Path) -> dict:
    """The trace dataset of a sweep: column -> its bytes (the run ids as a list), rows by run and time."""
    import numpy as np
    import pyarrow.parquet as pq

    table = pq.read_table(out / "traces").sort_by([("run_id", "ascending"), ("time", "ascending")])
    return {c: table.column(c).to_pylist() if c == "run_id" else np.asarray(table.column(c)).tobytes()
            for c in table.column_names}


def _untimed(out: Path) -> list[dict]:
    """The rows of a sweep's runs.csv without its timings."""
    timing = ("time", "wall", "phases", "us_per_step", "real_time_factor")
    return [{k: v for k, v in r.items() if not any(t in k for t in timing)} for r in rows_of(out)]


@pytest.mark.fmu
def test_pythonfmu_runs_on_a_shared_worker_give_the_results_of_fresh_ones(tmp_path, monkeypatch):
    """pythonfmu FMUs run their slaves in the worker's interpreter: a worker that runs
    them task after task (instantiated and freed per run) leaves no state from one run
    to the next, so the trace dataset and the table are those of a fresh worker per run,
    to the bit."""
    from cosim.sweep import pool, run_sweep

    grid = {"step": [0.05, 0.15], "m_L": [0.0, 300.0], "k": [130e3], "K_i": [2.4e-11]}
    path = reduced(tmp_path, "fig11_ftc_sweep.toml", grid)
    path.write_text(path.read_text().replace("[set]\n", '[set]\n"experiment.stop_time" = 1.0\n', 1))
    kw = dict(workers=1, progress=False, figures=False, backend="python")
    seen = []
    real, bound = pool.shares_workers, pool.tasks_per_worker
    monkeypatch.setattr(pool, "shares_workers", lambda tasks, sc: seen.append(real(tasks, sc)) or seen[-1])
    monkeypatch.setattr(pool, "tasks_per_worker", lambda sc, shared: seen.append(bound(sc, shared)) or seen[-1])
    shared = run_sweep(path, output=tmp_path / "shared", **kw)
    assert seen == [True, pool.PYTHON_TASKS_PER_WORKER]  # a worker runs them all
    monkeypatch.setattr(pool, "shares_workers", lambda tasks, sc: False)
    fresh = run_sweep(path, output=tmp_path / "fresh", **kw)
    assert shared["runs"] == fresh["runs"] == 4 and shared["errored"] == fresh["errored"] == 0
    assert _traces(tmp_path / "shared") == _traces(tmp_path / "fresh")
    assert _untimed(tmp_path / "shared") == _untimed(tmp_path / "fresh")


@pytest.mark.fmu
def test_a_sweep_that_keeps_no_run_folder_writes_the_dataset_of_one_that_keeps_them(tmp_path):
    """Without --keep-runs the runs write results.arrow (no results.csv, no fsync), the
    sweep reads it back: the trace dataset and the table are those of a sweep that
    writes and parses results.csv, to the bit (a zero leakage column of -0 included)."""
    import numpy as np
    import pyarrow.parquet as pq

    from cosim.sweep import run_sweep

    grid = {"step": [0.15], "m_L": [300.0], "k": [130e3], "K_i": [0.0, 2.4e-11]}
    path = reduced(tmp_path, "fig11_ftc_sweep.toml", grid)
    path.write_text(path.read_text().replace("[set]\n", '[set]\n"experiment.stop_time" = 0.5\n', 1))
    kw = dict(workers=1, progress=False, figures=False, backend="native")
    kept = run_sweep(path, output=tmp_path / "kept", keep_runs=True, **kw)
    lean = run_sweep(path, output=tmp_path / "lean", keep_runs=False, **kw)
    assert kept["runs"] == lean["runs"] == 2 and kept["errored"] == lean["errored"] == 0
    assert all(not list(d.glob("results.*")) for d in (tmp_path / "lean" / "runs").iterdir())

    def traces(out):
        table = pq.read_table(out / "traces").sort_by("run_id")
        return {c: np.asarray(table.column(c).to_numpy(zero_copy_only=False)) for c in table.column_names}

    a, b = traces(tmp_path / "kept"), traces(tmp_path / "lean")
    assert list(a) == list(b)
    assert (a["plant.Q_l_lpm"] == 0).any()
    for c in a:
        assert (a[c].tobytes() if c != "run_id" else list(a[c])) == (b[c].tobytes() if c != "run_id" else
                                                                     list(b[c])), c
    timing = ("time", "wall", "phases", "us_per_step", "real_time_factor")
    for x, y in zip(rows_of(tmp_path / "kept"), rows_of(tmp_path / "lean")):
        assert {k: v for k, v in x.items() if not any(t in k for t in timing)} == {
            k: v for k, v in y.items() if not any(t in k for t in timing)}


def test_the_pool_server_prepares_the_base_scenario_named_in_its_environment(tmp_path):
    """Importing cosim.sweep.prepared (the forkserver's last preload) with
    ``cosim.sweep.pool.PREPARE_ENV`` set extracts the FMUs, imports a pythonfmu FMU's
    modules and discretizes the envelope bounds; without it, nothing happens."""
    import json
    import os
    import subprocess

    from cosim.sweep.pool import PREPARE_ENV

    code = ("import json, sys; import cosim.sweep.prepared; from cosim import checks, fmi; "
            "mods = [m for m, v in list(sys.modules.items()) if any(str(getattr(v, '__file__', '') or '')"
            ".startswith(str(d)) for d in fmi._EXTRACTED.values())]; "
            "print(json.dumps([len(fmi._EXTRACTED), len(checks._MARKOV), len(mods)]))")
    base = str(SCENARIOS / "fig11_base_ftc.toml")
    env = dict(os.environ, **{PREPARE_ENV: json.dumps([base, {"experiment.stop_time": 0.5}])})
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    extracted, bounds, modules = json.loads(out.stdout)
    assert extracted == 2 and bounds == 2 and modules >= 2
    env.pop(PREPARE_ENV)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert json.loads(out.stdout) == [0, 0, 0]



PARENT_MODULES = """
import json, sys
from pathlib import Path

if __name__ == "__main__":
    from cosim.sweep import run_sweep

    s = run_sweep(Path(sys.argv[1]), Path(sys.argv[2]), workers=1, progress=False, figures=False)
    heavy = ("scipy.stats", "scipy.signal", "scipy.sparse", "cosim.scenario", "cosim.master", "fmpy", "pandas")
    print(json.dumps({"runs": s["runs"], "errored": s["errored"], "imported": [m for m in heavy if m in sys.modules]}))
"""

SMALL_SAMPLED = """base = "{base}"
name = "small"
[set]
"experiment.stop_time" = 0.5
"output.plot" = false
[dimension.m_L]
target = "fmu.plant.parameters.m_L"
values = [0.0, 300.0]
[dimension.f]
target = "fmu.plant.parameters.f"
range = [600.0, 1200.0]
sample = true
[sample]
method = "lhs"
n = 2
seed = 11
"""


@pytest.mark.fmu
def test_only_runs_that_may_rank_among_the_worst_write_their_report(tmp_path):
    """A sweep's run writes report.html only where it may still rank among the worst
    runs when it starts (``cosim.sweep.ranking``): each of the worst runs the summary
    lists keeps its report and summary, and of 12 runs ranked by their leakage (four
    without) a run without leakage that starts once five have leaked writes none."""
    import json
    import sqlite3

    from cosim.sweep import run_sweep

    grid = {"step": [0.05, 0.15], "m_L": [0.0, 300.0], "k": [130e3], "K_i": [0.0, 1.2e-11, 2.4e-11]}
    path = reduced(tmp_path, "fig11_ftc_sweep.toml", grid)
    text = path.read_text().replace("[set]\n", '[set]\n"experiment.stop_time" = 0.3\n', 1)
    path.write_text(text + '[figure]\nworst = "max_leak_lpm"\n')
    s = run_sweep(path, output=tmp_path / "out", workers=1, progress=False, figures=False, backend="native")
    assert s["runs"] == 12 and s["errored"] == 0
    worst = [w["run_id"] for w in s["worst"]]
    assert len(worst) == 5
    for rid in worst:
        assert {p.name for p in (tmp_path / "out" / "runs" / rid).iterdir()} == {"report.html", "summary.json"}
    con = sqlite3.connect(tmp_path / "out" / "runs.sqlite")
    files = {rid: json.loads(text)["files"] for rid, text in con.execute("SELECT run_id, summary FROM runs")}
    con.close()
    reported = {rid for rid, f in files.items() if "report.html" in f}
    assert set(worst) <= reported and 5 <= len(reported) < 12


@pytest.mark.fmu
def test_a_local_sweep_leaves_scipy_and_the_scenario_machinery_to_its_pool(tmp_path):
    """A local sweep with a sampled dimension draws its Latin hypercube and checks its
    base scenario in processes forked from its pool's forkserver, which has imported
    what they need for the workers: its own process imports neither scipy nor the
    scenario loader, the master or fmpy, and its runs run."""
    import json
    import subprocess

    sweep = tmp_path / "small.toml"
    sweep.write_text(SMALL_SAMPLED.format(base=(SCENARIOS / "fig11_base_ftc.toml").as_posix()), encoding="utf-8")
    script = tmp_path / "parent.py"
    script.write_text(PARENT_MODULES, encoding="utf-8")
    proc = subprocess.run([sys.executable, str(script), str(sweep), str(tmp_path / "out")], capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == {"runs": 4, "errored": 0, "imported": []}
