"""The rows a run records, received a block at a time while it steps.

The master (``cosim.master.Master``) hands each block of recorded rows (their times,
the ``[output] variables`` columns and the String columns' text) to a ``Recording``
as soon as the block is final: after each chunk of steps, and the last rows when the
run ends. A ``Recording`` keeps

- the rows of the output: every ``thin``-th row received and the last one
  (``thin_index``), in memory and, with a ``cosim.output.ResultsStream``, in the
  results file as each block arrives;
- with ``thin`` > 1, the ``dense`` columns (the variables checks need) at every row
  received, 8 bytes per value and row (and 8 for its time).

Nothing else of a block is kept, so the memory of the rows not recorded is that of
one block.
"""
from __future__ import annotations

import numpy as np

__all__ = ["Recording", "thin_index"]


def thin_index(n: int, k: int) -> np.ndarray:
    """Every k-th of n rows, and the last one.

    Parameters
    ----------
    n : int
        Rows.
    k : int
        Keep every k-th (from the first).

    Returns
    -------
    numpy.ndarray
        The row indices kept, increasing.
    """
    idx = np.arange(0, n, max(1, k))
    if n and idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    return idx


class Recording:
    """The recorded rows of a run, block by block.

    Parameters
    ----------
    names : sequence of str
        The columns of each block (``[output] variables``).
    thin : int
        Keep every ``thin``-th row received (and the last) as the output.
    dense : sequence of str
        Columns also kept at every row received (with ``thin`` > 1).
    stream : cosim.output.ResultsStream, optional
        Where the output rows go as they are kept.
    """

    def __init__(self, names, thin: int = 1, dense=(), stream=None):
        self.names, self.thin, self.stream = list(names), max(1, int(thin)), stream
        self.dense_names = [n for n in self.names if n in set(dense)] if self.thin > 1 else []
        self._dense_cols = [self.names.index(n) for n in self.dense_names]
        self.received = 0  # rows received
        self._out: list[tuple] = []  # (time, values, text) blocks of the output rows
        self._dense: list[tuple] = []  # (time, values) blocks of the dense columns
        self._last: tuple | None = None  # the last row received when it is not an output row (yet)

    @property
    def live(self) -> bool:
        """Whether blocks should come as each chunk completes: they are streamed, or
        thinned (then a block's rows not kept are dropped at once). Otherwise every
        row is kept and blocks may as well come at the end of the run."""
        return self.stream is not None or self.thin > 1

    def add(self, time: np.ndarray, values: np.ndarray, text: dict) -> None:
        """Receive a block of rows (final: no row of it changes later).

        Parameters
        ----------
        time : numpy.ndarray
            (k,) times [s].
        values : numpy.ndarray
            (k, len(names)) float64.
        text : dict
            ``{String column: list of its k values}``.
        """
        k = len(time)
        if not k:
            return
        if self._dense_cols:
            self._dense.append((time.copy(), values[:, self._dense_cols]))
        first = -self.received % self.thin  # the first row of this block with an index a multiple of thin
        self.received += k
        if self.thin == 1:
            self._keep(time, values, text)
        else:
            sel = slice(first, None, self.thin)
            if first < k:
                self._keep(time[sel], values[sel], {n: v[sel] for n, v in text.items()})
        last = k - 1
        self._last = None if (self.received - 1) % self.thin == 0 else (
            time[last:], values[last:].copy(), {n: v[last:] for n, v in text.items()})

    def _keep(self, time, values, text) -> None:
        if self.stream is not None:
            self.stream.write(time, values, text)
        self._out.append((time, values, text))

    def finish(self) -> tuple[np.ndarray, np.ndarray, dict]:
        """The output rows: the last row received is kept (and streamed) when it was not.

        Returns
        -------
        (numpy.ndarray, numpy.ndarray, dict)
            Times (n,), values (n, len(names)) and ``{String column: n values}`` (the
            String columns of the blocks received).
        """
        if self._last is not None:
            self._keep(*self._last)
            self._last = None
        texts = sorted({n for _, _, text in self._out for n in text})
        return self._join(self._out, len(self.names), texts)

    def dense(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Every row received of the ``dense_names`` columns (None when ``thin`` is 1,
        where the output holds every row, or without dense columns).

        Returns
        -------
        (numpy.ndarray, numpy.ndarray) or None
            Times (n,) and values (n, len(dense_names)).
        """
        if self.thin == 1 or not self._dense_cols:
            return None
        time, values, _ = self._join([(t, v, {}) for t, v in self._dense], len(self.dense_names), [])
        return time, values

    @staticmethod
    def _join(blocks: list, width: int, texts: list[str]):
        if not blocks:
            return np.zeros(0), np.zeros((0, width)), {n: [] for n in texts}
        time = np.concatenate([b[0] for b in blocks])
        values = np.concatenate([b[1] for b in blocks])
        text = {n: [s for b in blocks for s in b[2].get(n, ())] for n in texts}
        return time, values, text
