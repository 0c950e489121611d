"""The torsion's ramp of the section angle (geometry.torsion_ramp.torsion_ramp) through gaps the scan
leaves in it: a linear twist of 90 deg over 12 mm (the torsion tool's, as geometry.sweep makes
it) between two levels, stations 0.25 mm apart with 0.6 deg of noise (the realistic scans'
section angles along a straight), some of them unseen."""

from __future__ import annotations

import numpy as np
import pytest

from geometry.torsion_ramp import torsion_ramp

S0_MM, S1_MM, TWIST_DEG = 60.0, 72.0, 90.0


def _stations(unseen_from_mm: float, unseen_to_mm: float, seed: int = 0):
    """The stations' arc (m,) mm and section angle (m,) deg along a 48 mm straight, those in
    [unseen_from_mm, unseen_to_mm] left out."""
    s = np.arange(43.0, 91.0, 0.25)
    theta = 20.0 + TWIST_DEG * np.clip((s - S0_MM) / (S1_MM - S0_MM), 0.0, 1.0)
    theta = theta + np.random.default_rng(seed).normal(0.0, 0.6, len(s))
    seen = (s < unseen_from_mm) | (s > unseen_to_mm)
    return s[seen], theta[seen]


@pytest.mark.parametrize("gap", [(69.0, 73.0), (63.0, 70.0), (50.0, 55.0)])
def test_a_ramp_seen_on_both_sides_of_a_gap_reads_its_ends(gap):
    """The ramp's last 3 mm unseen, its middle 7 mm, or a gap in a level: its ends within 0.1
    mm (the 3.20 x 2.80 part's seed 0 read its end 1.7 mm past the gap), with standard errors
    under 0.1 mm, the twist within 0.5 deg."""
    ramp = torsion_ramp(*_stations(*gap))
    assert ramp is not None
    assert abs(ramp.s0_mm - S0_MM) < 0.1 and abs(ramp.s1_mm - S1_MM) < 0.1, ramp
    assert max(ramp.s0_se_mm, ramp.s1_se_mm, ramp.length_se_mm) < 0.1, ramp
    assert abs(ramp.twist_deg - TWIST_DEG) < 0.5, ramp


def test_a_ramp_whose_end_is_unseen_says_how_little_it_is_pinned():
    """3 mm of the ramp seen, then nothing until 1 mm past its end: that end's standard error
    over the straights' 0.15 mm bound, the seen end's well under it."""
    ramp = torsion_ramp(*_stations(63.0, 73.0))
    assert ramp is not None
    assert ramp.s1_se_mm > 0.15 and ramp.length_se_mm > 0.15, ramp
    assert ramp.s0_se_mm < 0.1 and abs(ramp.s0_mm - S0_MM) < 0.1, ramp


def test_a_level_straight_has_no_torsion():
    """A straight whose section does not turn (the same noise): no ramp."""
    s = np.arange(43.0, 91.0, 0.25)
    theta = 20.0 + np.random.default_rng(1).normal(0.0, 0.6, len(s))
    assert torsion_ramp(s, theta) is None


def test_a_ramp_whose_far_side_was_fitted_a_quarter_off_reads_its_twist():
    """A near-square section: past a 2.25 mm gap in the ramp its stations were fitted a quarter
    turn off, so both levels read alike (the 3.20 x 2.80 part's seed 7 read no torsion so): the
    ramp seen on both sides of the gap says which quarter, the twist reads 90 deg, its ends
    within 0.1 mm."""
    s, theta = _stations(68.5, 70.75)
    theta = theta - np.where(s > 70.0, 90.0, 0.0)
    ramp = torsion_ramp(s, theta)
    assert ramp is not None
    assert abs(ramp.twist_deg - TWIST_DEG) < 0.5, ramp
    assert abs(ramp.s0_mm - S0_MM) < 0.1 and abs(ramp.s1_mm - S1_MM) < 0.1, ramp


def test_a_level_straight_with_gaps_has_no_torsion():
    """A straight whose section does not turn, five gaps of 1.5 mm in it: no ramp."""
    s = np.arange(43.0, 91.0, 0.25)
    theta = 20.0 + np.random.default_rng(2).normal(0.0, 0.6, len(s))
    seen = np.ones(len(s), bool)
    for start_mm in (48.0, 56.0, 64.0, 72.0, 80.0):
        seen &= (s < start_mm) | (s > start_mm + 1.5)
    assert torsion_ramp(s[seen], theta[seen]) is None
