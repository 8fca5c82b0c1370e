"""How a sweep ranks its runs: values looked up in a run's summary, the worst runs.

A sweep lists its ``N_WORST`` worst runs by one column (``worst_key``), larger values
first and ties by index (``rank_key``), and keeps their folders, so that its report
links their reports (``WorstRuns``). The worst runs only get worse as runs come in: a
run that does not rank before the last of them when it starts never will
(``WorstRuns.bound``, ``may_rank``), and such a run writes no report of its own.
"""
from __future__ import annotations

import math

from ..output import json_safe

__all__ = ["PathError", "lookup", "scalar", "flatten_metrics", "worst_key", "N_WORST", "ranking_value",
           "rank_key", "WorstRuns", "may_rank"]


class PathError(KeyError):
    """A dotted path of ``lookup`` that names nothing in a run's summary; the path is
    its argument."""


def lookup(summary, path: str):
    """Follow ``path`` into a run's summary.

    Parameters
    ----------
    summary : dict
        The master's summary of one run.
    path : str
        ``a/b/key=value/0/c``: dict keys, list indices, ``key=value`` picks the first
        list element whose ``key`` equals ``value``.

    Returns
    -------
    object
        The value found; raises PathError when the path does not exist.
    """
    node = summary
    for seg in path.split("/"):
        if isinstance(node, list):
            if "=" in seg:
                key, _, want = seg.partition("=")
                for item in node:
                    if isinstance(item, dict) and str(item.get(key)) == want:
                        node = item
                        break
                else:
                    raise PathError(path)
            else:
                try:
                    node = node[int(seg)]
                except (ValueError, IndexError):
                    raise PathError(path) from None
        elif isinstance(node, dict) and seg in node:
            node = node[seg]
        else:
            raise PathError(path)
    return node


def scalar(value):
    """A summary value as a table cell: a number, a string or None (a bool as 0/1).

    Parameters
    ----------
    value : object
        A value of a run's summary.

    Returns
    -------
    int, float, str or None
        The value; None for anything else (lists, dicts).
    """
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, (int, float, str)) or value is None:
        return value
    return None


def flatten_metrics(metrics, prefix: str = "metric") -> dict:
    """A summary's metrics as table columns: ``metric.<name>`` (nested dicts joined by dots).

    Parameters
    ----------
    metrics : dict or None
        The summary's ``metrics``.
    prefix : str
        The columns' prefix.

    Returns
    -------
    dict
        Column name -> number (``scalar``; strings and non-scalars left out).
    """
    out = {}
    if isinstance(metrics, dict):
        for k, v in metrics.items():
            key = f"{prefix}.{k}"
            if isinstance(v, dict):
                out.update(flatten_metrics(v, key))
            elif scalar(v) is not None and not isinstance(v, str):
                out[key] = scalar(v)
    return out


def worst_key(spec) -> str | None:
    """The column that ranks the runs.

    Parameters
    ----------
    spec : cosim.sweep.spec.SweepSpec
        The sweep.

    Returns
    -------
    str or None
        ``[figure] worst``, else the first ``[columns]`` name, else None.
    """
    worst = spec.figure.get("worst")
    if worst:
        return worst
    return next(iter(spec.columns), None)


#: How many of the worst runs a summary lists (a sweep keeps their run folders, so that
#: its report links their reports).
N_WORST = 5


def ranking_value(spec, summary: dict | None) -> float | None:
    """The value that ranks a run among the worst (``worst_key``'s column), from its
    master summary.

    Parameters
    ----------
    spec : cosim.sweep.spec.SweepSpec
        The sweep.
    summary : dict or None
        The run's summary.json.

    Returns
    -------
    float or None
        The value, None when the run is not ranked (no such column, no number).
    """
    key = worst_key(spec)
    return _rank_value(key, spec.columns.get(key), summary) if key else None


def _rank_value(key: str, path: str | None, summary: dict | None) -> float | None:
    """``ranking_value`` of column ``key`` (``path`` into the summary for a ``[columns]``
    entry, None for a metric)."""
    if summary is None:
        return None
    if path is not None:
        try:
            value = scalar(lookup(summary, path))
        except PathError:
            value = None
    else:
        value = flatten_metrics(summary.get("metrics")).get(key)
    ranked = isinstance(value, (int, float)) and not isinstance(value, bool) and not math.isnan(value)
    return float(value) if ranked else None


def rank_key(value: float, index: int) -> tuple[float, int]:
    """Where a run of ``value`` ranks among the worst: the smaller the key, the worse the
    run (larger values first, ties by index).

    Parameters
    ----------
    value : float
        The run's ``ranking_value``.
    index : int
        The run's index.

    Returns
    -------
    tuple
        ``(-value, index)``.
    """
    return (-value, index)


class WorstRuns:
    """The runs ranked worst so far (``N_WORST`` of them, as the summary ranks them),
    whose folders a sweep keeps so that its report links their reports.

    Parameters
    ----------
    spec : cosim.sweep.spec.SweepSpec
        The sweep.
    """

    def __init__(self, spec):
        self.spec = spec
        self.top: list[tuple[float, int, str]] = []  # (*rank_key, run_id), the worst first

    def offer(self, marker: dict, summary: dict | None) -> None:
        """Rank a finished run by its master summary (as its ledger row holds it).

        Parameters
        ----------
        marker : dict
            The run's marker (``run_id``, ``index``).
        summary : dict or None
            Its summary.
        """
        value = ranking_value(self.spec, summary)
        if value is not None:
            entry = (*rank_key(value, marker.get("index", 0)), marker["run_id"])
            self.top = sorted([*self.top, entry])[:N_WORST]

    def __contains__(self, run_id: str) -> bool:
        return any(rid == run_id for *_, rid in self.top)

    def bound(self) -> dict | None:
        """What a run starting now needs to tell whether it may still rank among these
        (``may_rank``).

        Returns
        -------
        dict or None
            ``{"key", "path", "below"}``: the ranking column, its path into a summary
            (None for a metric), and the ``rank_key`` of the last of ``N_WORST`` worst
            runs (None while there are fewer); None when the sweep ranks no runs.
        """
        key = worst_key(self.spec)
        if not key:
            return None
        below = list(self.top[N_WORST - 1][:2]) if len(self.top) >= N_WORST else None
        return {"key": key, "path": self.spec.columns.get(key), "below": below}


#: the summary's metrics that ``cosim.run.save`` sets after the run's report (``_finish``),
#: as paths into the summary: a run ranked by one of them may always rank among the worst
#: (its value grows by the report's own time)
_SET_AFTER_REPORT = (("metrics", "wall_time_s"), ("metrics", "phases"))


def _set_after_report(key: str, path: str | None) -> bool:
    """Whether the ranking column ``key`` (``path`` into the summary, None for a metric
    column ``metric.<name>``) is one of ``_SET_AFTER_REPORT``."""
    segments = path.split("/") if path is not None else ["metrics", *key.split(".")[1:]]
    return tuple(segments[:2]) in _SET_AFTER_REPORT


def may_rank(bound: dict | None, summary: dict, index: int) -> bool:
    """Whether run ``index`` with ``summary`` may end among the worst runs of its sweep,
    whose folders (and reports) the sweep keeps. A run's report is written only then
    (``cosim.sweep.execute.execute``): the worst runs of a sweep only get worse as runs
    come in, so a run that does not rank before the last of them when it starts never will.

    Parameters
    ----------
    bound : dict or None
        ``WorstRuns.bound`` when the run started (None: no bound, True).
    summary : dict
        The run's summary as its report would show it.
    index : int
        The run's index (ties rank by it, as ``summarize`` does).

    Returns
    -------
    bool
        False only when the run cannot rank among the worst: its value (as summary.json
        holds it) ranks after the bound, or it has none (unranked runs never rank).
    """
    if bound is None or bound["below"] is None:
        return True
    key, path = bound["key"], bound["path"]
    if _set_after_report(key, path):
        return True
    value = _rank_value(key, path, json_safe(summary))
    return value is not None and rank_key(value, index) < tuple(bound["below"])
