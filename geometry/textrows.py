"""Numbers in text, a chunk at a time: the parser under the text scan formats.

A file is a read-only map (:func:`geometry.readers.map_file`); :func:`spans` walks it in views
of about CHUNK_BYTES that end at a line (or record) end, :func:`text_rows` turns the numeric
lines of a body into rows with ``np.fromstring`` (picking a deterministic subset of the lines
before parsing, when only so many are wanted), so a file costs its rows plus about one chunk.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from geometry.errors import ScanError

CHUNK_BYTES = 4 << 20
NUMBER_START = frozenset(b"0123456789+-.")
SEPARATORS = bytes.maketrans(b",;\t\r", b"    ")


def spans(data: np.ndarray, start: int, cut: bytes) -> Iterator[np.ndarray]:
    """Views of data[start:] of about CHUNK_BYTES, each ending just after the last ``cut`` (a
    line end or a record's last keyword) it holds; the rest goes to the next one. No copy."""
    pos, n = start, len(data)
    while pos < n:
        end = min(pos + CHUNK_BYTES, n)
        if end < n:
            tail = bytes(data[max(pos, end - 65536) : end])
            k = tail.rfind(cut)
            if k >= 0:
                end = end - len(tail) + k + len(cut)
        yield data[pos:end]
        pos = end


def chunks(data: np.ndarray, start: int, cut: bytes) -> Iterator[bytes]:
    """:func:`_spans` as bytes (one chunk copied at a time)."""
    for span in spans(data, start, cut):
        yield span.tobytes()


def numbers(text: bytes, name: str, dtype: type = np.float64) -> np.ndarray:
    """All numbers of a whitespace-separated numeric text, (k,); ScanError for other text."""
    try:
        return np.fromstring(text, dtype=dtype, sep=" ")
    except ValueError:
        raise ScanError(f"{name}: text that is no numbers where numbers belong (corrupt)") from None


#: ASCII STL keywords: letters other than an exponent's e become blanks (the stray e's of the
#: keywords, always after a blank, are blanked next), so only the numbers remain
def pick(n: int, max_points: int, seed: int) -> np.ndarray | slice:
    """Sorted indices of a deterministic uniform subset of max_points (or a few less) of n rows
    (drawn with replacement, repeats dropped: no permutation of n); all of them: a slice."""
    if n <= max_points:
        return slice(None)
    rng = np.random.default_rng(seed)
    # enough draws that the distinct ones are about max_points, then exactly max_points of them;
    # the distinct ones in order marked on n flags (a byte a row, a twelfth of an xyz float32
    # file's bytes): 400k of a 1 M-point cloud 12.6 -> 6.2 ms against sorting the draws
    # (np.unique's hashing took 30 ms for 110k draws)
    hit = np.zeros(n, bool)
    hit[rng.integers(0, n, int(max_points * (1.0 + 1.2 * max_points / n)) + 16)] = True
    draws = np.flatnonzero(hit)
    if len(draws) > max_points:
        keep = np.zeros(len(draws), bool)
        keep[rng.choice(len(draws), max_points, replace=False)] = True
        draws = draws[keep]
    return draws


def text_rows(
    data: np.ndarray,
    start: int,
    n_cols: int,
    name: str,
    max_points: int | None,
    seed: int,
    max_rows: int | None = None,
    with_end: bool = False,
):
    """Numeric rows of a text body from byte ``start``: (r, n_cols) float64, in chunks.

    Lines that do not start with a number (comments, headers, blank) are skipped; commas,
    semicolons and tabs separate like blanks. With max_points, a deterministic uniform subset of
    about that many rows is kept (picked per chunk before parsing). max_rows: stop after that
    many data lines. with_end: also return the byte offset after the last line read.
    """
    rng = np.random.default_rng(seed)
    total = len(data) - start
    parts, taken, pos = [], 0, start
    keep_p = 1.0
    for arr in spans(data, start, b"\n"):
        ends = np.flatnonzero(arr == 10)
        if len(ends) == 0 or ends[-1] != len(arr) - 1:
            ends = np.r_[ends, len(arr) - 1]
        starts = np.r_[0, ends[:-1] + 1]
        data_line = np.isin(arr[np.minimum(starts, len(arr) - 1)], list(NUMBER_START))
        data_line &= ends > starts
        if max_rows is not None:
            room = max_rows - taken
            cum = np.cumsum(data_line)
            if cum[-1] >= room:  # the block ends in this piece
                last = int(np.searchsorted(cum, room))
                data_line[last + 1 :] = False
                piece_end = int(ends[last]) + 1
            else:
                piece_end = len(arr)
        else:
            piece_end = len(arr)
        if max_points is not None and taken == 0 and keep_p == 1.0:
            per_line = max(len(arr) / max(len(ends), 1), 1.0)
            keep_p = min(1.0, 1.05 * max_points / max(total / per_line, 1.0))
        n_data = int(data_line.sum())
        taken += n_data
        sel = data_line & (rng.random(len(starts)) < keep_p) if keep_p < 1.0 else data_line
        parts.append(_parse_lines(arr, starts[sel], ends[sel], n_cols, name))
        pos += piece_end
        if max_rows is not None and taken >= max_rows:
            break
    rows = np.concatenate(parts) if parts else np.zeros((0, n_cols))
    if max_rows is not None and taken < max_rows:
        raise ScanError(f"{name}: truncated file ({taken} of {max_rows} rows)")
    if max_points is not None and len(rows) > max_points:
        rows = rows[np.sort(rng.choice(len(rows), max_points, replace=False))]
    return (rows, pos) if with_end else rows


def _parse_lines(
    arr: np.ndarray, starts: np.ndarray, ends: np.ndarray, n_cols: int, name: str
) -> np.ndarray:
    """The lines [starts, ends] (inclusive ends) of the bytes arr parsed as (k, n_cols) rows;
    extra columns of a line are an error unless every line has the same count."""
    if len(starts) == 0:
        return np.zeros((0, n_cols))
    if len(starts) == int(np.sum(starts[1:] == ends[:-1] + 1)) + 1:
        text = arr[starts[0] : ends[-1] + 1].tobytes()  # consecutive lines: no gather
    else:  # a mask over the bytes of the lines picked
        bounds = np.empty(2 * len(starts), np.int64)
        bounds[0::2], bounds[1::2] = starts, ends + 1
        runs = np.diff(np.r_[0, bounds, len(arr)])
        text = arr[np.repeat(np.arange(len(runs)) % 2 == 1, runs)].tobytes()
    text = text.translate(SEPARATORS)
    vals = numbers(text, name)
    per_line = len(vals) / len(starts)
    if per_line != int(per_line) or per_line < n_cols:
        raise ScanError(f"{name}: rows of unequal length or not numbers (corrupt text)")
    return vals.reshape(len(starts), int(per_line))[:, :n_cols]


def first_row_columns(data: np.ndarray, start: int, name: str) -> int:
    """How many numbers the first data line from ``start`` holds."""
    head = bytes(data[start : start + (1 << 16)])
    for line in head.splitlines():
        if line[:1] and line[0] in NUMBER_START:
            return len(line.translate(SEPARATORS).split())
    raise ScanError(f"{name}: no numeric rows")
