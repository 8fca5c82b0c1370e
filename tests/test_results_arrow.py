"""results.arrow reads back as results.csv does; ``unsynced`` skips the fsyncs; the
envelope bounds' responses are cached per input."""
from __future__ import annotations

import contextlib
import os

import numpy as np
import pytest

from cosim import checks, output
from cosim.master import Result
from cosim.sweep.report import load_series

#: columns whose CSV text reads back in each way: floats with -0, NaNs of either sign, infinities
#: and the smallest subnormal; whole numbers with -0 (read as integers); whole numbers
#: written with an exponent (read as floats); zeros of both signs
COLUMNS = {
    "float": [-0.0, 0.1, 1.0000000000000002, -2.5, 5e-324],
    "nan": [np.nan, -np.nan, 1.0, np.inf, -np.inf],
    "whole": [-0.0, 3.0, -7.0, 0.0, 12.0],
    "exponent": [-0.0, 1e15, 2e16, 0.0, -1e20],
    "zeros": [-0.0, 0.0, -0.0, -0.0, 0.0],
}


def result(columns: dict) -> Result:
    names = list(columns)
    values = np.column_stack([np.array(v, float) for v in columns.values()])
    n = len(values)
    return Result(time=np.arange(n) * 1e-3, names=names, values=values, types=["Real"] * len(names),
                  units=[None] * len(names), status="ok", error=None, steps=n - 1, order=[])


def test_results_arrow_reads_back_bit_for_bit_as_results_csv(tmp_path):
    """The rows of results.arrow are those pyarrow's CSV reader gives for results.csv:
    the same columns in the same order, the same bits (-0 of a whole-number column as 0,
    NaN as the NaN "nan" parses to, -0 of a float column kept)."""
    res = result(COLUMNS)
    (tmp_path / "csv").mkdir()
    (tmp_path / "arrow").mkdir()
    output.write_csv(tmp_path / "csv" / output.RESULTS_CSV, res)
    output.write_arrow(tmp_path / "arrow" / output.RESULTS_ARROW, res)
    a, b = load_series(tmp_path / "csv"), load_series(tmp_path / "arrow")
    assert list(a) == list(b) == ["time", *COLUMNS]
    for name in a:
        assert a[name].dtype == b[name].dtype == np.float64
        assert a[name].tobytes() == b[name].tobytes(), name
    assert np.signbit(b["float"][0]) and not np.signbit(b["whole"][0]) and not np.signbit(b["zeros"]).any()


def test_results_arrow_at_an_interval_holds_the_rows_of_results_csv_decimated(tmp_path):
    """``write_arrow(..., interval)`` keeps every k-th row of what results.csv reads back,
    to the bit: the CSV reader's whole-column reading (-0 of a whole-number column as 0)
    is decided over every row, not the rows kept. Column "mostly" is whole at every kept
    row (-0 among them) but not elsewhere: its -0 stays -0, as in results.csv."""
    n = 21
    mostly = np.where(np.arange(n) % 2 == 0, 0.0, 0.5)
    mostly[0] = -0.0
    columns = {"mostly": mostly, "whole": np.where(np.arange(n) % 3 == 0, -0.0, 2.0),
               "wave": np.sin(np.arange(n) * 0.1)}
    res = result(columns)
    (tmp_path / "csv").mkdir()
    (tmp_path / "arrow").mkdir()
    output.write_csv(tmp_path / "csv" / output.RESULTS_CSV, res)
    output.write_arrow(tmp_path / "arrow" / output.RESULTS_ARROW, res, interval=2e-3)
    want = output.decimate(load_series(tmp_path / "csv"), 2e-3)
    got = load_series(tmp_path / "arrow")
    assert list(got) == list(want) == ["time", *columns] and len(got["time"]) == 11
    for name in want:
        assert got[name].tobytes() == want[name].tobytes(), name
    assert np.signbit(got["mostly"][0]) and not np.signbit(got["whole"]).any()
    again = output.decimate(got, 2e-3)  # the sweep's own decimation leaves them as they are
    assert all(again[k].tobytes() == got[k].tobytes() for k in got)


def test_unsynced_replaces_a_file_by_removing_it_first(tmp_path, monkeypatch):
    """Inside ``unsynced`` a file is replaced by removing it and renaming the new one onto
    the free name (a rename over an existing file costs ext4 a writeback); outside, the
    new file is renamed over the old one (atomic). Either way no temporary is left."""
    renamed = []
    real = os.replace
    monkeypatch.setattr(os, "replace", lambda a, b: renamed.append(os.path.exists(b)) or real(a, b))
    path = tmp_path / "summary.json"
    for scratch in (True, False):
        output.write_summary(path, {"status": "old"})
        renamed.clear()
        with output.unsynced() if scratch else contextlib.nullcontext():
            assert output.synced() is not scratch
            output.write_summary(path, {"status": "new"})
        assert renamed == [not scratch]
        assert '"new"' in path.read_text()
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]


def test_metrics_are_those_of_each_columns_finite_values():
    """``cosim.output.metrics``: final value, min, max and max |value| of the finite values
    of each column (numpy's reductions over them) as Python floats, None without one:
    the same JSON as that definition, -0 and 0 alike, over every column below."""
    import json
    import math

    def plain(col):
        fin = col[np.isfinite(col)]
        final = float(col[-1]) if len(col) and math.isfinite(col[-1]) else None
        if not len(fin):
            return {"final": final, "min": None, "max": None, "max_abs": None}
        return {"final": final, "min": float(np.min(fin)), "max": float(np.max(fin)),
                "max_abs": float(np.max(np.abs(fin)))}

    rng = np.random.default_rng(7)
    for n in (0, 1, 5, 40):
        columns = {"zeros": [0.0, -0.0] * n, "plus_zeros": [0.0] * (2 * n), "neg": -np.abs(rng.normal(size=2 * n)),
                   "wave": rng.normal(size=2 * n),
                   "gaps": rng.choice([0.0, -0.0, 1.5, -2.0, np.nan, np.inf, -np.inf], size=2 * n),
                   "nan": [np.nan] * (2 * n)}
        res = result(columns)
        got = output.metrics(res)
        assert json.dumps(got) == json.dumps({k: plain(np.array(v, float)) for k, v in columns.items()})


def test_a_truncated_results_arrow_reads_as_no_series(tmp_path):
    output.write_arrow(tmp_path / output.RESULTS_ARROW, result(COLUMNS))
    data = (tmp_path / output.RESULTS_ARROW).read_bytes()
    (tmp_path / output.RESULTS_ARROW).write_bytes(data[: len(data) // 2])
    assert output.read_arrow(tmp_path / output.RESULTS_ARROW) is None


def test_unsynced_writes_whole_files_without_fsync(tmp_path, monkeypatch):
    """Inside ``unsynced`` atomic writes and the results stream rename complete files into
    place without fsync; outside, each file is fsynced before it is renamed."""
    synced = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: synced.append(fd) or real(fd))
    res = result(COLUMNS)

    def write_all(folder):
        folder.mkdir()
        output.write_summary(folder / "summary.json", {"status": "ok"})
        output.write_arrow(folder / output.RESULTS_ARROW, res)
        stream = output.ResultsStream(folder / output.RESULTS_CSV, res.names)
        stream.write(res.time, res.values)
        stream.commit()

    with output.unsynced():
        write_all(tmp_path / "scratch")
    assert synced == []
    write_all(tmp_path / "durable")
    assert len(synced) == 3
    for name in ("summary.json", output.RESULTS_ARROW, output.RESULTS_CSV):
        assert (tmp_path / "scratch" / name).read_bytes() == (tmp_path / "durable" / name).read_bytes()
    assert not [p for p in (tmp_path / "scratch").iterdir() if p.name.startswith(".")]


def test_unsynced_restores_fsync_when_its_block_raises(monkeypatch):
    with pytest.raises(RuntimeError), output.unsynced():
        raise RuntimeError("run failed")
    synced = []
    monkeypatch.setattr(os, "fsync", synced.append)
    output._fsync(7)
    assert synced == [7]


def test_unsynced_holds_in_its_own_thread_only(monkeypatch):
    """A file another thread writes while one thread is inside ``unsynced`` is fsynced."""
    import threading

    synced = []
    monkeypatch.setattr(os, "fsync", synced.append)
    with output.unsynced():
        other = threading.Thread(target=output._fsync, args=(5,))
        other.start()
        other.join()
        output._fsync(6)
    assert synced == [5]


def test_a_cached_bound_response_is_the_computed_one_and_keyed_by_the_input_bits(monkeypatch):
    """A response served from the cache equals the one computed afresh, bit for bit; an
    input differing in one bit (0 against -0) is computed, not served."""
    bound = checks.LTI.from_tf([1.0], [0.02, 1.0])
    u = np.full(2001, 0.15)
    u[0] = 0.0
    first = bound.response(u, 1e-3)
    first[5] = 99.0  # the caller's copy: the cache is not changed through it
    monkeypatch.setattr(checks, "_RESPONSES", {})
    fresh = bound.response(u, 1e-3)
    again = bound.response(u.copy(), 1e-3)
    assert again.tobytes() == fresh.tobytes() and fresh[5] != 99.0
    v = u.copy()
    v[0] = -0.0
    other = bound.response(v, 1e-3)
    assert len(checks._RESPONSES) == 2 and np.signbit(other[0])


def test_the_results_writers_do_not_import_pandas(tmp_path):
    """write_arrow and csv_rows build their Arrow columns without pyarrow.array, whose
    first call imports pandas (where installed): a sweep's workers never use pandas,
    and it is not in their forkserver's preload (cosim.sweep.pool.PRELOAD)."""
    pytest.importorskip("pandas")
    import subprocess
    import sys

    from cosim.sweep.pool import PRELOAD

    assert "pandas" not in PRELOAD
    code = f"""
import sys
import numpy as np
from cosim import output
from cosim.master import Result
values = np.array([[1.0, -0.0], [np.nan, 2.0]])
res = Result(time=np.array([0.0, 1e-3]), names=["a", "b"], values=values, types=["Real"] * 2,
             units=[None] * 2, status="ok", error=None, steps=1, order=[])
output.write_arrow(output.Path({str(tmp_path / "r.arrow")!r}), res)
assert output.csv_rows(res.time, values, ["a", "b"]) == b"0,1,-0\\n0.001,nan,2\\n"
sys.exit(3 if "pandas" in sys.modules else 0)
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr or "pandas was imported"
    back = output.read_arrow(tmp_path / "r.arrow")
    assert list(back) == ["time", "a", "b"] and back["b"][1] == 2.0 and np.isnan(back["a"][1])
