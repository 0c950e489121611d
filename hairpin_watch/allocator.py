"""glibc's allocator held to a scan analysis' working set: a process-wide setting, made where the
process starts (:func:`hairpin_watch.cli.main`, so the daemon and every command get it).

An analysis allocates and frees arrays of up to tens of MB (a million-point cloud's columns) over
and over. glibc serves a block above its mmap threshold (128 KiB at the start, rising to the
largest block freed, at most 32 MiB) with fresh pages from the kernel, each zeroed on its first
touch, and hands a heap's free top back to the kernel beyond its trim threshold (twice the mmap
threshold): the next analysis faults the same memory in again. With the threshold at its 32 MiB
ceiling from the start and a trim threshold of 128 MiB the arrays come from the heap and stay
there. On the speed benchmark's scans (181k-triangle STL, 1 M-point PLY; loaded 2-core VM, three
alternated rounds) a fresh process's first analysis has half the page faults (about 30k -> 16k)
and half the system time (0.13 -> 0.06 s), a warm one a tenth of the faults (9k -> 0.5k) and
0.01 s of system time instead of 0.02 to 0.05 s; at a load of 3 the first analysis's wall
time STL 0.92 -> 0.73 s, PLY 0.88 -> 0.63 s.
"""

from __future__ import annotations

import ctypes
import sys

#: mallopt's parameters (glibc's malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
#: blocks below this come from the heap (glibc's own ceiling for its rising threshold)
MMAP_THRESHOLD_BYTES = 32 * 2**20
#: free memory at a heap's top kept for the next analysis up to this
TRIM_THRESHOLD_BYTES = 128 * 2**20


def hold_heap() -> bool:
    """Set the two thresholds by glibc's mallopt; False (and nothing changed) where the C library
    has no mallopt (not glibc) or refuses them."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt  # the process's own C library
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(
        mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
        and mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)
    )
