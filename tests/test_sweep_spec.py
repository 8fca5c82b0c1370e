"""Sweep files: parsing, grids, levels, seeded samples, how dimensions combine."""
from __future__ import annotations

import itertools
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from cosim.sweep.spec import SweepError, load_sweep, run_id


def write(tmp_path, body, base="base.toml"):
    (tmp_path / "base.toml").write_text('[fmu.plant]\nsource = "EHA"\n', encoding="utf-8")
    path = tmp_path / "sweep.toml"
    path.write_text(f'base = "{base}"\n' + textwrap.dedent(body), encoding="utf-8")
    return path


GRID = """
[set]
"check.0.tolerance" = 1e-3
[dimension.step]
target = "signal.ref.amplitude"
values = [0.05, 0.10, 0.15]
[dimension.k]
targets = ["fmu.plant.parameters.k"]
range = [0.0, 130e3]
levels = 3
"""

SAMPLED = GRID + """
[dimension.tau_m]
target = "fmu.plant.parameters.tau_m"
range = [2.3, 4.0]
sample = true
[dimension.C]
target = "fmu.plant.parameters.C"
range = [2.2e-12, 7.03e-12]
sample = true
spacing = "log"
[sample]
method = "lhs"
n = 4
seed = 7
"""


def test_full_factorial_order_and_overrides(tmp_path):
    spec = load_sweep(write(tmp_path, GRID))
    runs = spec.runs()
    assert spec.n_runs() == len(runs) == 9
    expected = list(itertools.product([0.05, 0.10, 0.15], [0.0, 65e3, 130e3]))
    assert [(r.values["step"], r.values["k"]) for r in runs] == expected  # first dim slowest
    assert runs[4].overrides == {
        "check.0.tolerance": 1e-3,
        "signal.ref.amplitude": 0.10,
        "fmu.plant.parameters.k": 65e3,
    }
    assert [r.index for r in runs] == list(range(9))
    assert len({r.run_id for r in runs}) == 9
    assert runs[4].run_id == run_id(4, runs[4].overrides)
    assert runs[4].run_id.startswith("00004-")


def test_lhs_spread_is_stratified_and_reproducible(tmp_path):
    spec = load_sweep(write(tmp_path, SAMPLED))
    runs = spec.runs()
    assert len(runs) == spec.n_runs() == 9 * 4
    # grid combination major, sample minor: each combo has 4 consecutive runs
    for i, combo in enumerate(itertools.product([0.05, 0.10, 0.15], [0.0, 65e3, 130e3])):
        assert {(r.values["step"], r.values["k"]) for r in runs[4 * i : 4 * i + 4]} == {combo}
    tau = np.array([r.values["tau_m"] for r in runs])
    C = np.array([r.values["C"] for r in runs])
    # one Latin hypercube of 36 points: exactly one point per 1/36 stratum
    u_tau = (tau - 2.3) / (4.0 - 2.3)
    u_C = np.log(C / 2.2e-12) / np.log(7.03e-12 / 2.2e-12)
    for u in (u_tau, u_C):
        assert sorted(np.floor(u * 36).astype(int)) == list(range(36))
    again = load_sweep(write(tmp_path, SAMPLED)).runs()
    assert [r.run_id for r in again] == [r.run_id for r in runs]
    assert [r.values for r in again] == [r.values for r in runs]
    other = load_sweep(write(tmp_path, SAMPLED.replace("seed = 7", "seed = 8"))).runs()
    assert other[0].values["tau_m"] != runs[0].values["tau_m"]


def test_cross_pairing_reuses_the_design(tmp_path):
    spec = load_sweep(write(tmp_path, SAMPLED + 'pairing = "cross"\n'))
    runs = spec.runs()
    assert len(runs) == 36
    first = [r.values["tau_m"] for r in runs[:4]]
    for i in range(9):
        assert [r.values["tau_m"] for r in runs[4 * i : 4 * i + 4]] == first
    u = (np.array(first) - 2.3) / 1.7
    assert sorted(np.floor(u * 4).astype(int)) == [0, 1, 2, 3]


def test_random_method_in_range(tmp_path):
    spec = load_sweep(write(tmp_path, SAMPLED.replace('"lhs"', '"random"')))
    tau = [r.values["tau_m"] for r in spec.runs()]
    assert all(2.3 <= t <= 4.0 for t in tau) and len(set(tau)) == 36


def test_only_sampled_dimensions(tmp_path):
    body = """
[dimension.f]
target = "fmu.plant.parameters.f"
range = [600.0, 1200.0]
sample = true
[sample]
n = 5
seed = 1
"""
    runs = load_sweep(write(tmp_path, body)).runs()
    assert len(runs) == 5 and all(600 <= r.values["f"] <= 1200 for r in runs)


@pytest.mark.parametrize(
    "body, message",
    [
        ("[dimension.a]\nvalues = [1]\n", "sweep.toml: [dimension.a]: give exactly one of 'target' or 'targets'"),
        ('[dimension.a]\ntarget = "x.y"\n', "sweep.toml: [dimension.a]: give 'values' or a 'range'"),
        ('[dimension.a]\ntarget = "x.y"\nrange = [2, 1]\nlevels = 2\n',
         "sweep.toml: [dimension.a] range: lo 2.0 > hi 1.0"),
        ('[dimension.a]\ntarget = "x.y"\nrange = [0, 1]\n',
         "sweep.toml: [dimension.a] levels: missing (required for a range, unless sample = true)"),
        ('[dimension.a]\ntarget = "x.y"\nrange = [0, 1]\nsample = true\n',
         "sweep.toml: sample: missing; dimensions with sample = true need"),
        ('[dimension.a]\ntarget = "x.y"\nvalues = [1]\nstep = 2\n', "sweep.toml: [dimension.a] step: unknown key"),
        ('[dimension.a]\ntarget = "x.y"\nvalues = [1]\n[dimension.b]\ntarget = "x.y"\nvalues = [2]\n',
         "sweep.toml: [dimension.b]: target 'x.y' is also varied by dimension.a"),
        ('[set]\n"x.y" = 1\n[dimension.a]\ntarget = "x.y"\nvalues = [1]\n', "target 'x.y' is also fixed in [set]"),
        ('[dimension.a]\ntarget = "x.y"\nrange = [0, 1]\nsample = true\n[sample]\nn = 3\n',
         "sweep.toml: [sample] seed: missing; an integer >= 0 is required"),
        ('[dimension.a]\ntarget = "x.y"\nrange = [0, 1]\nsample = true\n[sample]\nn = 3\nseed = 1\nmethod = "sobol"\n',
         "sweep.toml: [sample] method: must be 'lhs' or 'random', got 'sobol'"),
        ('[dimension.a]\ntarget = "nodot"\nvalues = [1]\n',
         "sweep.toml: [dimension.a] target: expected dotted override key"),
        ("stop = 3\n[dimension.a]\ntarget = 'x.y'\nvalues = [1]\n",
         "sweep.toml: stop: unknown key (keys: base, name, description, set, dimension, sample, columns, figure, "
         "figure_name, trace_interval)"),
    ],
)
def test_bad_sweep_files_give_one_line_errors(tmp_path, body, message):
    with pytest.raises(SweepError) as err:
        load_sweep(write(tmp_path, body))
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_missing_base_and_cli_error_is_one_line(tmp_path):
    path = write(tmp_path, GRID, base="nope.toml")
    with pytest.raises(SweepError, match="sweep.toml: base: scenario file 'nope.toml' not found"):
        load_sweep(path)
    proc = subprocess.run([sys.executable, "-m", "cosim.sweep", str(path)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == ["error: sweep.toml: base: scenario file 'nope.toml' not found"]


def test_list_prints_runs(tmp_path):
    path = write(tmp_path, GRID)
    proc = subprocess.run([sys.executable, "-m", "cosim.sweep", str(path), "--list"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert lines[-1] == "9 runs (of 9)"
    assert lines[0].startswith("00000-") and "step=0.05, k=0" in lines[0]


def test_sweep_help_lists_options_examples_and_exit_codes(capsys):
    from cosim.sweep import main

    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "examples:" in out and "--rerun-failed" in out and "--backend native" in out
    assert "130 interrupted" in out


SERVER_DRAW = """
import importlib, json, sys
from cosim.sweep.execute import DEFAULT_RUNNER
from cosim.sweep.pool import start_server

if __name__ == "__main__":
    cli = importlib.import_module("cosim.sweep.cli")
    start_server(DEFAULT_RUNNER)
    unit = cli._sampler(DEFAULT_RUNNER)("lhs", 9, 3, 11)
    print(json.dumps({"unit": unit.tolist(), "stats": "scipy.stats" in sys.modules}))
"""


def test_a_local_sweeps_latin_hypercube_is_drawn_by_its_pool_server_bit_for_bit(tmp_path):
    """A default-runner local sweep draws its Latin hypercube in a process forked from
    the pool's forkserver (which imported scipy for the workers): the same points to
    the bit as drawn here, and the sweep's process never imports scipy.stats."""
    import json

    from model.sampling import unit_design

    script = tmp_path / "draw.py"
    script.write_text(SERVER_DRAW, encoding="utf-8")
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout)
    assert not got["stats"]
    assert np.array_equal(np.array(got["unit"]), unit_design("lhs", 9, 3, 11))


@pytest.mark.parametrize("body", [GRID, SAMPLED, SAMPLED + 'pairing = "cross"\n'])
def test_the_run_sequence_makes_each_run_of_the_list_when_asked(tmp_path, body):
    """``run_sequence`` holds the design only and makes run i from its index: the same
    runs as ``runs``, by index, slice and from the end; the tasks made from it (``Tasks``)
    are made as they are asked for, a subset by its positions."""
    from cosim.sweep.execute import Tasks
    from cosim.sweep.spec import Runs

    spec = load_sweep(write(tmp_path, body))
    runs, seq = spec.runs(), spec.run_sequence()
    grid, sampled, n = spec.grid_dimensions, spec.sampled_dimensions, spec.n_samples
    combos, cross = list(itertools.product(*(d.values for d in grid))), spec.pairing == "cross"
    if sampled:  # the expansion written out: grid combination major, sample point minor
        unit = spec.design(n if cross else n * len(combos))
        points = np.column_stack([d.scale(unit[:, j]) for j, d in enumerate(sampled)])
    expected = []
    for i, combo in enumerate(combos):
        for j in range(n if sampled else 1):
            values = dict(zip((d.name for d in grid), combo))
            if sampled:
                values.update({d.name: float(x) for d, x in zip(sampled, points[j] if cross else points[i * n + j])})
            expected.append(values)
    assert [r.values for r in seq] == expected and [r.index for r in seq] == list(range(len(expected)))
    assert len(seq) == len(runs) == spec.n_runs()
    assert [seq[i] for i in range(len(seq))] == runs and seq[-1] == runs[-1]
    part = seq[3:7]
    assert isinstance(part, Runs) and list(part) == runs[3:7] and part[-1] == runs[6]
    made = []

    def make(run):
        made.append(run.index)
        return {"run_id": run.run_id}

    tasks = Tasks(seq, make)
    assert isinstance(tasks.positions, range) and made == []
    some = tasks.subset([1, 3, 4])
    assert len(some) == 3 and some[1] == {"run_id": runs[3].run_id} and made == [3]
    assert some[1:] == [{"run_id": runs[3].run_id}, {"run_id": runs[4].run_id}]
