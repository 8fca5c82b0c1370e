"""Streamed results: rows go to results.csv's temporary file as each chunk completes.

- ``Recording`` keeps every k-th row and the last (``thin_index``) whatever the block
  sizes, and the checked columns at every row;
- the streamed file is byte for byte ``write_csv`` of the result;
- after every chunk the temporary file holds every row up to the point reached;
- a run killed with SIGKILL mid-run leaves a temporary file of whole, valid rows that
  ends at a chunk boundary.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from cosim import output as O
from cosim.master import Master
from cosim.recording import Recording, thin_index
from cosim.scenario import load

ROOT = Path(__file__).resolve().parents[1]
FIG8 = ROOT / "scenarios" / "fig8_ftc_step.toml"
NAMES = ["a.x", "a.s", "b.y"]


def _blocks(n: int, sizes, seed: int = 1):
    """n rows (time, values, text) cut into blocks of the given sizes (cycled)."""
    rng = np.random.default_rng(seed)
    time = np.arange(n) * 1e-3
    values = rng.standard_normal((n, len(NAMES)))
    values[:, 1] = np.nan
    text = [f"s{i},\"q\"" for i in range(n)]
    out, i, j = [], 0, 0
    while i < n:
        k = min(sizes[j % len(sizes)], n - i)
        out.append((time[i:i + k], values[i:i + k], {"a.s": text[i:i + k]}))
        i, j = i + k, j + 1
    return time, values, text, out


@pytest.mark.parametrize("n, thin, sizes", [(1, 1, [1]), (100, 1, [7, 1, 30]), (100, 7, [7, 1, 30]),
                                            (101, 10, [10]), (99, 10, [10, 3]), (5, 10, [2])])
def test_a_recording_keeps_every_kth_row_and_the_last_and_streams_them(tmp_path, n, thin, sizes):
    time, values, text, blocks = _blocks(n, sizes)
    stream = O.ResultsStream(tmp_path / "results.csv", NAMES)
    rec = Recording(NAMES, thin, dense=["b.y"], stream=stream)
    for b in blocks:
        rec.add(*b)
    t, v, txt = rec.finish()
    idx = thin_index(n, thin)
    np.testing.assert_array_equal(t, time[idx])
    np.testing.assert_array_equal(v, values[idx])
    assert txt == {"a.s": [text[i] for i in idx]}
    dense = rec.dense()
    if thin == 1:
        assert dense is None  # the output holds every row
    else:
        np.testing.assert_array_equal(dense[0], time)
        np.testing.assert_array_equal(dense[1], values[:, [2]])
        assert rec.dense_names == ["b.y"]
    stream.commit()
    res = type("R", (), {"time": t, "values": v, "names": NAMES, "text": txt})
    O.write_csv(tmp_path / "whole.csv", res)
    assert (tmp_path / "results.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.csv", "whole.csv"]


def test_an_aborted_stream_leaves_nothing(tmp_path):
    stream = O.ResultsStream(tmp_path / "results.csv", NAMES)
    stream.write(np.zeros(2), np.zeros((2, 3)), {})
    assert len(list(tmp_path.iterdir())) == 1  # the temporary file
    stream.abort()
    stream.abort()
    assert list(tmp_path.iterdir()) == []


def _lines(path: Path) -> list[str]:
    data = path.read_bytes()
    assert data.endswith(b"\n")  # whole lines only
    return data.decode().splitlines()


def test_after_every_chunk_the_file_holds_every_row_up_to_the_point_reached(tmp_path, monkeypatch):
    import cosim.master

    monkeypatch.setattr(cosim.master, "CHUNK_MAX", 37)
    sc = load(FIG8, {"experiment.stop_time": 1.0}, backend="native")
    stream = O.ResultsStream(tmp_path / "results.csv", sc.output.variables)
    seen = []

    def progress(n, _total):
        lines = _lines(stream.tmp)
        seen.append(n)
        assert len(lines) == 1 + n + 1  # header, points 0 .. n
        assert float(lines[-1].split(",")[0]) == pytest.approx(n * sc.experiment.step_size, abs=1e-12)

    m = Master(sc, recording=Recording(sc.output.variables, stream=stream))
    try:
        m.instantiate()
        m.initialize()
        m.run(progress)
    finally:
        m.free()
    res = m.collect()
    stream.commit()
    assert res.status == "ok" and len(seen) > 20 and seen[-1] == 1000
    O.write_csv(tmp_path / "whole.csv", res)
    assert (tmp_path / "results.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()


CHUNK = 500

DRIVER = textwrap.dedent(f"""
    import sys
    import cosim.master
    from cosim import run
    cosim.master.CHUNK_FIRST = cosim.master.CHUNK_MAX = {CHUNK}  # chunk boundaries at multiples of {CHUNK}
    cosim.master.CHUNK_SECONDS = 1e9  # (no chunk is shortened for time)
    collect = cosim.master.Master.collect

    def stepped(self):  # a mark: the stepping has ended
        open(sys.argv[2] + ".stepped", "w").close()
        return collect(self)

    cosim.master.Master.collect = stepped
    run.run_file(sys.argv[1], output=sys.argv[2], overrides={{"experiment.stop_time": 1e4, "output.plot": False}},
                 backend="native", report=False)
""")


def test_a_killed_run_leaves_every_row_up_to_its_last_chunk(tmp_path):
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen([sys.executable, "-c", DRIVER, str(FIG8), str(out)], cwd=ROOT, env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        tmp = None
        while time.monotonic() < deadline and p.poll() is None:
            found = list(out.glob(".results.csv.*.tmp")) if out.exists() else []
            if found and found[0].stat().st_size > 200_000:
                tmp = found[0]
                break
            time.sleep(0.02)
        assert tmp is not None, p.stderr.read().decode() if p.poll() is not None else "no rows in 120 s"
        # stopped first, so that the kill does not land inside a write (Linux cuts a
        # regular-file write short at a page for a fatal signal): the file then ends
        # where the last chunk's write ended
        p.send_signal(signal.SIGSTOP)
        while Path(f"/proc/{p.pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "T":
            time.sleep(0.01)
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        p.stderr.close()
    assert p.returncode == -signal.SIGKILL
    assert not Path(f"{out}.stepped").exists()  # killed while stepping
    assert not (out / "results.csv").exists()
    lines = _lines(tmp)
    header = lines[0].split(",")
    sc = load(FIG8, backend="native")
    assert header == ["time", *sc.output.variables]
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    assert rows.shape[1] == len(header) and np.isfinite(rows).all()
    n = len(rows) - 1  # points 0 .. n
    assert 0 < n < 10**6 and n % CHUNK == 0  # mid-run (of 1e7 steps), the last row the end of a chunk
    np.testing.assert_array_equal(rows[:, 0], np.arange(n + 1) * sc.experiment.step_size)


FIG10 = ROOT / "scenarios" / "fig10_ftc_leak.toml"


def test_the_memory_estimate_counts_rows_kept_not_steps_stepped(monkeypatch):
    from cosim.scenario import ScenarioError

    monkeypatch.setenv("EHA_MAX_RESULT_MB", "64")
    over = {"experiment.stop_time": 1e5, "output.interval": 1.0}  # 1e8 steps, 1e5 rows
    sc = load(FIG10, {**over, "check": []}, backend="native")
    assert sc.experiment.n_steps == 10**8
    with pytest.raises(ScenarioError, match=r"^fig10_ftc_leak.toml: \[experiment\]: 100000000 steps recording "
                                            r"\d+ columns every 1000 step\(s\) and 1 checked variable\(s\) every step "
                                            r"need an estimated [\d.]+ GiB of memory"):
        load(FIG10, over, backend="native")  # its check reads x_p at every step
