"""runs.parquet: the columns pyarrow would build from the rows (types, nulls, values),
written from their buffers, so that the sweep's process never imports pandas."""
from __future__ import annotations

import math
import subprocess
import sys

import pytest

from cosim.sweep import report


def rows():
    return [{"index": i, "run_id": f"r{i}", "x": None if i % 3 == 0 else i * 0.5 - 3.0,
             "n": None if i % 4 == 0 else i - 10, "s": None if i % 5 == 0 else f"é,\"{i}\"",
             "mixed": i if i % 2 else f"t{i}", "flag": i % 2 == 0, "nan": math.nan, "empty": ""}
            for i in range(23)]


def test_runs_parquet_holds_the_columns_pyarrow_array_builds(tmp_path):
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    table = rows()
    report.write_table(table, tmp_path)
    got = pq.read_table(tmp_path / "runs.parquet")
    assert got.column_names == report._columns(table)
    want = {"index": pa.int64(), "run_id": pa.string(), "x": pa.float64(), "n": pa.int64(), "s": pa.string(),
            "mixed": pa.string(), "flag": pa.string(), "nan": pa.float64(), "empty": pa.string()}
    assert {f.name: f.type for f in got.schema} == want
    for name in got.column_names:
        vals = [r.get(name) for r in table]
        kinds = {type(v) for v in vals if v is not None}
        if pa.types.is_floating(want[name]):
            ref = pa.array([math.nan if v is None else float(v) for v in vals], pa.float64())
        elif kinds <= {int}:
            ref = pa.array(vals, pa.int64())
        else:
            ref = pa.array([None if v is None else str(v) for v in vals], pa.string())
        col = got.column(name).combine_chunks()
        assert col.null_count == ref.null_count, name
        assert [("nan" if isinstance(v, float) and math.isnan(v) else v) for v in col.to_pylist()] == [
            ("nan" if isinstance(v, float) and math.isnan(v) else v) for v in ref.to_pylist()], name


def test_writing_the_runs_table_imports_no_pandas(tmp_path):
    pytest.importorskip("pandas")
    code = f"""
import sys
from pathlib import Path
from cosim.sweep import report
report.write_table([{{"index": 0, "run_id": "a", "x": 1.5, "n": None, "s": "t"}}], Path({str(tmp_path)!r}))
sys.exit(3 if "pandas" in sys.modules else 0)
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr or "pandas was imported"
    assert (tmp_path / "runs.parquet").is_file()
