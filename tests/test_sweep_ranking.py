"""A sweep's run writes its report only where it may still rank among the worst runs
(``cosim.sweep.ranking``): every run the sweep ends up keeping as one of its worst has
its report, whatever the order the runs finish in."""
from __future__ import annotations

import random
from types import SimpleNamespace

import numpy as np
import pytest

from cosim.sweep.ranking import N_WORST, WorstRuns, may_rank, ranking_value


def spec(columns=None, worst=None):
    return SimpleNamespace(columns=columns or {"violation": "checks/0/max_violation"},
                           figure={"worst": worst} if worst else {})


def summary(value):
    return {"checks": [{"max_violation": value}], "metrics": {"wall_time_s": 0.01, "max_abs_u": value}}


def offer(worst, value, index):
    """``worst`` (a WorstRuns) offered run ``index`` of ``value``, as the sweep offers it."""
    worst.offer({"run_id": f"r{index}", "index": index}, summary(value))


def test_no_bound_until_there_are_n_worst_runs():
    worst = WorstRuns(spec())
    for i in range(N_WORST - 1):
        offer(worst, 1.0, i)
        assert worst.bound()["below"] is None
        assert may_rank(worst.bound(), summary(0.0), 99)
    offer(worst, 1.0, N_WORST - 1)
    assert worst.bound() == {"key": "violation", "path": "checks/0/max_violation", "below": [-1.0, N_WORST - 1]}
    assert WorstRuns(spec(columns={"x": "a"}, worst=None)).bound()["key"] == "x"


def test_a_run_ranks_before_the_bound_by_value_then_by_index():
    bound = {"key": "violation", "path": "checks/0/max_violation", "below": [-2.0, 10]}
    assert may_rank(bound, summary(3.0), 50)
    assert not may_rank(bound, summary(1.0), 0)
    assert may_rank(bound, summary(2.0), 9)  # a tie ranks by index
    assert not may_rank(bound, summary(2.0), 11)
    assert not may_rank(bound, summary(None), 0)  # unranked runs never rank
    assert not may_rank(bound, summary(float("nan")), 0)


def test_a_value_is_ranked_as_summary_json_holds_it():
    """The run's summary in memory may hold numpy numbers and infinities; the sweep ranks
    the summary.json of the run (non-finite numbers null)."""
    bound = {"key": "violation", "path": "checks/0/max_violation", "below": [-2.0, 10]}
    assert may_rank(bound, summary(np.int64(5)), 50)
    assert not may_rank(bound, summary(float("inf")), 0)
    assert ranking_value(spec(), {"checks": [{"max_violation": None}]}) is None


def test_a_run_ranked_by_its_own_timing_always_writes_its_report():
    """wall_time_s and the phases grow by the report's own writing: no bound holds (a
    metric column or a [columns] path to them alike)."""
    for key, path in (("metric.wall_time_s", None), ("metric.phases.report", None),
                      ("wall_time_s", "metrics/wall_time_s"), ("t", "metrics/phases/step")):
        bound = {"key": key, "path": path, "below": [-1e9, 0]}
        assert may_rank(bound, summary(0.0), 5)
    bound = {"key": "metric.max_abs_u", "path": None, "below": [-1e9, 0]}
    assert not may_rank(bound, summary(0.0), 5)


@pytest.mark.parametrize("seed", range(20))
def test_every_final_worst_run_could_rank_when_it_started(seed):
    """Runs start roughly in index order (a retried or resumed run starts late) and finish
    in any order (several in flight, ties in value): each takes the bound of the worst
    runs collected when it starts; every run among the final worst had may_rank true,
    and most runs had it false."""
    rng = random.Random(seed)
    worst = WorstRuns(spec())
    n, in_flight = 200, rng.randint(1, 12)
    values = [rng.choice([0.0, 0.0, 0.5, 1.0, rng.random()]) for _ in range(n)]
    order = sorted(range(n), key=lambda i: i + rng.choice([0, 0, 0, rng.randint(0, n)]))
    running, wrote, started = [], set(), 0
    while started < n or running:
        while started < n and len(running) < in_flight:
            running.append((order[started], worst.bound()))
            started += 1
        index, bound = running.pop(rng.randrange(len(running)))
        if may_rank(bound, summary(values[index]), index):
            wrote.add(index)
        offer(worst, values[index], index)
    final = {i for _, i, _ in worst.top}
    assert len(final) == N_WORST and final <= wrote
    assert len(wrote) < n // 2
