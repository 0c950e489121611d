"""A batch of independent stations (or rows) worked as two halves, on two threads (two cores).

The section fits work on batches: per-station arrays (n_sec, ...) and per-point arrays (m, ...)
whose stations sec (m,) int are sorted (each station's points one run). A fit's stations do not
interact, so the batch splits at the station boundary nearest half its points, and NumPy
releases the GIL inside its loops, so the two halves run at once. Each half does on its rows
exactly what the whole batch would do on them: the result is the same bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")

#: below this many points one thread: a thread's start costs more than it saves
MIN_POINTS = 10_000


@dataclass
class Half:
    """One half of a batch: its stations and points (slices of the batch's rows), the stations
    sec (k,) int of its points counted from its first, and how many stations it has."""

    stations: slice
    points: slice
    sec: np.ndarray
    n_sec: int


def in_halves(
    fit: Callable[[Half], T], sec: np.ndarray, n_sec: int, min_points: int = MIN_POINTS
) -> list[T]:
    """``fit(half)`` for the first and the second :class:`Half` of a batch (sec (m,) int
    sorted), the second on a thread of its own; one call for the whole batch when it is small
    or its stations are not sorted. Returns the results in order."""
    m = len(sec)
    s0 = int(sec[m // 2]) if m else 0
    i0 = int(np.searchsorted(sec, s0))
    if m < min_points or i0 == 0 or np.any(sec[1:] < sec[:-1]):
        return [fit(Half(slice(0, n_sec), slice(0, m), sec, n_sec))]
    first = Half(slice(0, s0), slice(0, i0), sec[:i0], s0)
    second = Half(slice(s0, n_sec), slice(i0, m), sec[i0:] - s0, n_sec - s0)
    return _both(fit, first, second)


def in_row_halves(work: Callable[[slice], T], n_rows: int, min_rows: int = MIN_POINTS) -> list[T]:
    """``work(rows)`` for the first and the second half of n_rows independent rows (slices),
    the second on a thread of its own; one call for all when they are few."""
    if n_rows < min_rows:
        return [work(slice(0, n_rows))]
    return _both(work, slice(0, n_rows // 2), slice(n_rows // 2, n_rows))


def _both(work: Callable[[Any], T], first: Any, second: Any) -> list[T]:
    """[work(first), work(second)], the second on a thread of its own."""
    with ThreadPoolExecutor(max_workers=1) as pool:
        later = pool.submit(work, second)
        return [work(first), later.result()]
