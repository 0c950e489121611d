"""The face fit of a shallow bend is at what its points can pin: benchmarks/face_radius_bound.py
on one scan of the independent generator (the realistic profile, the 3-D part's 30 deg bend 4)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_the_shallow_bends_face_fit_is_at_its_cramer_rao_bound():
    done = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "face_radius_bound.py"), "--cases",
         "3.20x2.80:402"],
        capture_output=True, text=True, cwd=str(REPO), timeout=600, check=True,
    )  # fmt: skip
    line = done.stdout.strip().splitlines()[-1]
    got = re.search(
        r"its fit's se ([\d.]+); bound ([\d.]+), whole arc ([\d.]+), tangent to the lines "
        r"([\d.]+); radius_se_mm ([\d.]+)",
        line,
    )
    assert got, line
    fit_se, bound, whole, tangent, reported = map(float, got.groups())
    # efficient for its points: its own se within a fifth or so of the bound from them
    assert 0.85 < fit_se / bound < 1.3, line
    # the arc's ends hold more (the whole arc's bound lower); the lines add little
    assert whole < bound and 0.9 * whole < tangent <= whole, line
    # what is reported carries what the fit does not see on top
    assert reported > fit_se, line
