"""results.csv: header and rows written by library CSV writers, read back by csv.reader."""
from __future__ import annotations

import csv

import numpy as np

from cosim.master import Result
from cosim.output import write_csv


def test_a_structured_fmi_name_is_one_quoted_column(tmp_path):
    """A structured FMI 2.0 name such as ``a[1,2]`` holds a comma: it stays one column."""
    names = ["plant.a[1,2]", "plant.b[3].c", "ctrl.u"]
    values = np.array([[1.5, -2.0, 0.25], [np.nan, 4.0, 1e-300]])
    res = Result(time=np.array([0.0, 1e-3]), names=names, values=values, types=["Real"] * 3,
                 units=[None] * 3, status="ok", error=None, steps=1, order=[])
    write_csv(tmp_path / "results.csv", res)
    with open(tmp_path / "results.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["time", *names]
    assert [len(r) for r in rows] == [4, 4, 4]
    got = np.array([[float(v) for v in r] for r in rows[1:]])
    np.testing.assert_array_equal(got, np.column_stack([res.time, values]))
