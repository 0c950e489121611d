"""The allocator setting of hairpin_watch.allocator is applied: in a fresh process a 16 MiB array is
mapped from the kernel by default and comes from the heap once the CLI's entry point has run."""

import ctypes
import subprocess
import sys

import pytest

# a fresh interpreter: how many blocks glibc maps for one 16 MiB array (mallinfo2's hblks)
CODE = """
import contextlib, ctypes, io, sys
import numpy as np
class Info(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in
                ("arena ordblks smblks hblks hblkhd usmblks fsmblks uordblks fordblks keepcost").split()]
libc = ctypes.CDLL(None)
libc.mallinfo2.restype = Info
if sys.argv[1] == "cli":
    from hairpin_watch import cli
    with contextlib.redirect_stdout(io.StringIO()):
        assert cli.main([]) == 2  # no command: the help, after the setting
before = libc.mallinfo2().hblks
a = np.ones(2**21)
print(libc.mallinfo2().hblks - before)
"""


def _mapped_blocks(how: str) -> int:
    out = subprocess.run(
        [sys.executable, "-c", CODE, how], capture_output=True, text=True, check=True
    )
    return int(out.stdout.split()[-1])


@pytest.mark.skipif(
    not sys.platform.startswith("linux") or not hasattr(ctypes.CDLL(None), "mallinfo2"),
    reason="glibc 2.33 or later only",
)
def test_the_cli_keeps_an_analysis_arrays_on_the_heap() -> None:
    assert _mapped_blocks("default") == 1
    assert _mapped_blocks("cli") == 0
