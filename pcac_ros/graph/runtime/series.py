"""Append-only columns of numbers for what a node records once per tick."""
from __future__ import annotations

import numpy as np


class Series:
    """An append-only column of ``float64`` (or ``int64``) values, used like the list it
    replaces: ``append``, ``len``, truth, indexing (a Python scalar), slices and
    ``np.asarray`` (views of the values so far).

    8 bytes a value where a list of Python floats costs about 32: the per-tick statistics of a
    long real-time run (360 000 ticks an hour at T_s = 0.01) made the plant grow by 120 MiB an
    hour (docs/graph.md, "Measured"). The storage doubles when full, so a controller that
    answers more often than expected is still recorded.

    Parameters
    ----------
    dtype : numpy dtype
        ``np.float64`` (default) or ``np.int64`` (nanosecond stamps).
    capacity : int
        Values to allocate at first (the run's expected count).
    """

    __slots__ = ("_data", "_size")

    def __init__(self, dtype=np.float64, capacity: int = 1024):
        self._data = np.empty(max(16, int(capacity)), dtype=dtype)
        self._size = 0

    def append(self, value) -> None:
        size = self._size
        if size == self._data.size:
            self._data = np.concatenate([self._data, np.empty_like(self._data)])
        self._data[size] = value
        self._size = size + 1

    def __len__(self) -> int:
        return self._size

    def __getitem__(self, index):
        values = self._data[:self._size]
        if isinstance(index, slice):
            return values[index]
        return values[index].item()            # IndexError past the end, as a list's

    def __iter__(self):
        return iter(self._data[:self._size].tolist())

    def __array__(self, dtype=None, copy=None):
        values = self._data[:self._size]
        if dtype is not None:
            values = values.astype(dtype, copy=False)
        return values.copy() if copy else values

    @property
    def values(self) -> np.ndarray:
        """The values so far (a view: valid until the next :meth:`append`)."""
        return self._data[:self._size]
