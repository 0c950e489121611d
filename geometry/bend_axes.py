"""Which way a section lies, by the course of the centerline.

A near-square section seen from one side does not say which of its pairs of faces is which: a
keystone fit turned by a quarter fits three seen faces as well (the nominal's sizes are only a
weak prior against hundreds of points), and a station that starts near the wrong quarter stays
there. The course says which:

- along a straight the section keeps its angle in the transport frame, or twists it slowly (a
  torsion), never by a quarter from one station to the next: its stations' angles mod 90 deg
  follow one line, and the quarter most of its stations fit is the straight's;
- a bend turns the tangent about one axis of the section, its binormal ``b = t x dt/ds``: the
  width axis of an h bend, the height axis of a w bend, whatever the section's aspect; and it
  does not twist the section, so of ``b`` and ``t x b`` the width axis is the one nearer the
  width axis of the straights on either side.

:func:`section_angles` gives the start angles of a pass's stations so (a station near where the
course puts it keeps its own), :func:`quarter_turns` carries a keystone's shape (hw, hh, tx, ty)
through the quarter turns of its frame that this takes.
"""

from __future__ import annotations

import numpy as np

#: turning (1/mm) above which a station is in a bend and its binormal is the bend's axis (a
#: bend's inner radius up to ~30 mm)
BENT_PER_MM = 0.03
#: a stretch below that turning shorter than this between two bent ones is part of the bend (a
#: rough course's turning comes and goes), mm
GAP_MM = 2.0
#: a run of bent stations whose tangent turns less than this is no bend, deg
MIN_TURN_DEG = 5.0
#: a straight's stations within this arc of a bend's end give the width axis it meets, mm
END_MM = 8.0
#: a station turns about one of the straights' section axes when its binormal lies this close
#: to one, deg (else its turning is a wobble of a rough course)
ON_AXIS_DEG = 15.0
#: a straight's angles are smoothed by a running median over this arc (a torsion stays), mm
SMOOTH_MM = 5.0
#: a station within this of the course's angle keeps its own, deg
KEEP_DEG = 10.0
QUARTER = 0.5 * np.pi


def section_angles(
    turning: np.ndarray,
    t: np.ndarray,
    e1: np.ndarray,
    e2: np.ndarray,
    theta: np.ndarray,
    seen: np.ndarray,
    spacing_mm: float,
) -> np.ndarray:
    """Section angles (n,) rad of n consecutive stations spacing_mm apart, from their own
    theta (n,) rad (seen (n,) bool: the stations a pass fitted):

    - a straight (between bends: runs of stations turning more than BENT_PER_MM, gaps up to
      GAP_MM closed): each seen station on its line (their angles mod 90 deg unwrapped along
      it, a running median over SMOOTH_MM) in the quarter most of them fit (a stretch between
      gaps that may hide a torsion in the quarter most of its own fit: :func:`_quarters`);
    - a bend: the width axis of the straights beside it (within END_MM of its ends, each
      straight's seen stations, weighed by their votes for its quarter) carried through it in
      the transport frame, made exact by the station's bend axis b = t x turning (b or t x b,
      whichever is nearer) where b lies within ON_AXIS_DEG of it (elsewhere the turning is a
      rough course's wobble). A run that turns less than MIN_TURN_DEG or reaches a leg's end is
      no bend, and keeps theta; so does a bend with no seen straight beside it, and a run that
      twists the section between its straights (:func:`_twisted`: a torsion).

    A station within KEEP_DEG of the course's angle keeps its own (its fit knows better than a
    line); each other angle is given mod 180 deg nearest theta. turning (n, 3) 1/mm: the
    turning of the tangent (:func:`geometry.passes._turning`); t, e1, e2 (n, 3): the tangents
    and the transport frame the angles are measured in (from e1 toward e2)."""
    kappa = np.linalg.norm(turning, axis=1)
    bent = _closed(kappa > BENT_PER_MM, max(int(round(GAP_MM / spacing_mm)), 1))
    out = np.array(theta, dtype=float, copy=True)
    straights = {}
    for j0, j1 in _runs(~bent):
        got = _straight_axis(theta[j0:j1], seen[j0:j1], spacing_mm)
        if got is not None:
            axis, votes = got
            part = seen[j0:j1]
            out[j0:j1][part] = _nearest_mod_pi(axis, theta[j0:j1][part])
            straights[j0], straights[j1] = (axis, votes), (axis, votes)
    reach = max(int(round(END_MM / spacing_mm)), 1)
    b = np.cross(t, turning) / np.maximum(kappa, 1e-12)[:, None]
    theta_b = np.arctan2(np.sum(b * e2, 1), np.sum(b * e1, 1))
    for i0, i1 in _runs(bent):
        if i0 == 0 or i1 == len(theta):
            continue  # a leg's end (a rough course hooks there): no bend
        if np.dot(t[i0], t[i1 - 1]) > np.cos(np.radians(MIN_TURN_DEG)):
            continue  # a wobble of a rough course, or a bend too slight to tell its axis
        # the width axis each straight meets the bend with (doubled: an axis has no sign)
        meet = 0j
        if i0 in straights:
            axis, votes = straights[i0]
            meet += votes * np.exp(2j * np.mean(axis[-reach:]))
        if i1 in straights:
            axis, votes = straights[i1]
            meet += votes * np.exp(2j * np.mean(axis[:reach]))
        if meet == 0 or _twisted(straights, i0, i1, reach, t):
            continue
        ref = 0.5 * np.angle(meet)
        # the bend's axis b or t x b, whichever is nearer it: its offset mod 90 deg
        off = (theta_b[i0:i1] - ref + 0.5 * QUARTER) % QUARTER - 0.5 * QUARTER
        axis = ref + np.where(np.abs(off) < np.radians(ON_AXIS_DEG), off, 0.0)
        out[i0:i1] = _nearest_mod_pi(axis, theta[i0:i1])
    # a station near where the course puts it keeps its own fit
    near = np.abs((out - theta + 0.5 * np.pi) % np.pi - 0.5 * np.pi) < np.radians(KEEP_DEG)
    return np.where(near, theta, out)


#: a run of bent stations turning less than this between straights whose width axes part by
#: more than TWIST_APART_DEG is a torsion's stretch that a rough course took for a bend, deg (a
#: 90 deg torsion's boxes turned the first pass's course by 5 to 10 deg)
TWIST_RUN_DEG, TWIST_APART_DEG = 15.0, 30.0


def _twisted(straights: dict, i0: int, i1: int, reach: int, t: np.ndarray) -> bool:
    """Whether the bent run i0:i1 (tangents t (n, 3)) is a torsion, not a bend: it turns less
    than TWIST_RUN_DEG and the straights on both sides of it (straights: their axes and votes
    by the run's ends) meet it with width axes more than TWIST_APART_DEG apart (mod 180 deg; a
    bend does not twist the section). Carrying one straight's axis through it had the stations
    before a 90 deg torsion (4.50 x 2.36 wire, independent scan generators, seed 4) started 70
    deg off, and the part read with no torsion."""
    if i0 not in straights or i1 not in straights:
        return False
    if np.dot(t[i0], t[i1 - 1]) < np.cos(np.radians(TWIST_RUN_DEG)):
        return False
    a0 = np.mean(straights[i0][0][-reach:])
    a1 = np.mean(straights[i1][0][:reach])
    apart = abs((a1 - a0 + 0.5 * np.pi) % np.pi - 0.5 * np.pi)
    return bool(apart > np.radians(TWIST_APART_DEG))


def _straight_axis(
    theta: np.ndarray, seen: np.ndarray, spacing_mm: float
) -> tuple[np.ndarray, float] | None:
    """A straight's width axis (j,) rad at each of its j seen stations (angles theta (k,) rad,
    seen (k,) bool) and its votes (how many more seen stations fit its quarter than the other),
    or None (fewer than 3 seen). The angles mod 90 deg, unwrapped, give the axes' line (a
    torsion turns it); each seen station votes for the quarter it sits in on that line."""
    ids = np.flatnonzero(seen)
    if len(ids) < 3:
        return None
    line = np.unwrap(4.0 * theta[ids]) / 4.0  # the axes mod 90 deg, continuous
    odd = np.round((theta[ids] - line) / QUARTER).astype(int) % 2 == 1
    votes = abs(2 * int(odd.sum()) - len(ids))
    # a station off its neighbours' line is a bad fit: the line's running median
    half = min(max(int(round(0.5 * SMOOTH_MM / spacing_mm)), 1), (len(ids) - 1) // 2)
    pad = np.pad(line, half, mode="edge")
    line = np.median(np.lib.stride_tricks.sliding_window_view(pad, 2 * half + 1), axis=1)
    return line + QUARTER * _quarters(ids, odd, spacing_mm), float(votes)


#: a run of unseen stations this long inside a straight may hide a torsion (no torsion tool
#: twists over less), mm
TWIST_GAP_MM = 3.0
#: a stretch of a straight between such gaps keeps its own quarter when this share of its
#: seen stations (and at least TWIST_VOTES) fit it
TWIST_SHARE, TWIST_VOTES = 0.8, 5


def _quarters(ids: np.ndarray, odd: np.ndarray, spacing_mm: float) -> np.ndarray:
    """Whether each of a straight's seen stations (ids (j,) int, in order) lies a quarter off
    its axes' line (j,) float 0 or 1: the quarter most of them fit (odd (j,) bool: those that
    fit the odd one), except on a stretch between gaps of TWIST_GAP_MM that fits the other
    quarter by TWIST_SHARE: the line's angles mod 90 deg cannot follow a torsion it does not
    see, and a 90 deg torsion (4.50 x 2.36 wire, independent scan generators, seed 2) unseen
    in its 9 mm had the stations on one side of it started a quarter off and read no straight
    there."""
    major = 2 * int(odd.sum()) > len(ids)
    out = np.full(len(ids), float(major))
    cuts = np.flatnonzero(np.diff(ids) * spacing_mm > TWIST_GAP_MM) + 1
    for part in np.split(np.arange(len(ids)), cuts) if len(cuts) else ():
        n_odd = int(odd[part].sum())
        own = 2 * n_odd > len(part)
        agree = max(n_odd, len(part) - n_odd)
        if own != major and agree >= max(TWIST_SHARE * len(part), TWIST_VOTES):
            out[part] = float(own)
    return out


#: a step of the width axis between two consecutive samples this near a quarter turn is the
#: section's quarter ambiguity, not a twist, deg
QUARTER_STEP_DEG = 15.0
#: a section at least this much wider than high does not fit a quarter turn off: a step across
#: an unmeasured run of TWIST_GAP_MM or more is the twist of a torsion the scan did not see
SQUARE_ASPECT = 1.5


def continuous_angles(
    theta: np.ndarray,
    valid: np.ndarray | None = None,
    spacing_mm: float = 0.0,
    aspect: float = 1.0,
) -> np.ndarray:
    """The width axis's angle (n,) rad along a centerline from its samples' theta (n,) rad,
    continuous: unwrapped mod 180 deg (an axis has no sign), a quarter turn taken out of each
    step between consecutive samples within QUARTER_STEP_DEG of one. A near-square section fits a
    quarter turn off as well (see the module), and two such steps (a station fitted a quarter
    off between two on the line) would read as half a turn of torsion over two samples; a
    quarter step mod 180 deg has no sign either way, and no torsion turns a section so far
    between two samples. Other steps (a torsion ramping, or across a gap of unmeasured
    samples) stay; so does a quarter step inside a run of unmeasured samples (valid (n,) bool,
    spacing_mm apart) of TWIST_GAP_MM or more when the section's aspect (width over height) is
    SQUARE_ASPECT or more: the samples there take the angle of the nearest measured section, so
    the step is whatever a torsion twisted the section across the gap (a 5.00 x 2.00 part's
    torsion, its middle 9.5 mm unseen, stepped 75 deg there and read no torsion with it taken
    out; independent scan generators, seed 15)."""
    line = np.unwrap(2.0 * theta) / 2.0
    step = np.diff(line)
    quarter = np.abs(np.abs(step) - QUARTER) < np.radians(QUARTER_STEP_DEG)
    if valid is not None and aspect >= SQUARE_ASPECT and spacing_mm > 0.0:
        quarter &= ~_in_long_gaps(np.asarray(valid, bool), spacing_mm)
    return line - np.r_[0.0, np.cumsum(np.where(quarter, QUARTER * np.sign(step), 0.0))]


def _in_long_gaps(valid: np.ndarray, spacing_mm: float) -> np.ndarray:
    """Whether each step (n - 1,) between consecutive samples (valid (n,) bool, spacing_mm
    apart) lies inside a run of unmeasured samples between two measured ones that spans
    TWIST_GAP_MM or more."""
    out = np.zeros(max(len(valid) - 1, 0), bool)
    for j0, j1 in _runs(~valid):
        if 0 < j0 and j1 < len(valid) and (j1 - j0 + 1) * spacing_mm >= TWIST_GAP_MM:
            out[j0 - 1 : j1] = True  # the steps from the last measured to the next
    return out


def _nearest_mod_pi(axis: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """The axis angles (k,) rad, each shifted by whole half turns to lie nearest theta (k,)."""
    return axis + np.pi * np.round((theta - axis) / np.pi)


def quarter_turns(theta_from: np.ndarray, theta_to: np.ndarray, shape: np.ndarray) -> np.ndarray:
    """Keystone shapes (n, 4) (hw, hh, tx, ty) fitted in frames at angles theta_from (n,) rad,
    seen from frames at theta_to (n,) rad: each whole quarter turn between the two (the nearest)
    swaps the sizes and the tapers (the flats become the flanks). In a frame a quarter turn on
    (x' = y, y' = -x), the flanks |x| = hw - ty y are the flats |y'| = hw - ty x', and the flats
    |y| = hh - tx x the flanks |x'| = hh + tx y'."""
    k = np.round((theta_to - theta_from) / QUARTER).astype(int) % 4
    out = np.array(shape, dtype=float, copy=True)
    for _ in range(3):
        turn = k > 0
        hw, hh, tx, ty = out[turn].T
        out[turn] = np.stack([hh, hw, ty, -tx], 1)
        k = np.where(turn, k - 1, k)
    return out


def _closed(mask: np.ndarray, gap: int) -> np.ndarray:
    """mask (n,) bool with its False runs of up to gap samples between two True runs set."""
    out = mask.copy()
    for j0, j1 in _runs(~mask):
        if 0 < j0 and j1 < len(mask) and j1 - j0 <= gap:
            out[j0:j1] = True
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """The runs of True in mask (n,) bool as (start, stop) index pairs."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(np.int8), 0]))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


#: a pair of faces seen whole measures one of the reference's half sizes when it lies within this
#: share of their difference (hw - hh) of it
SIZE_SHARE = 0.35
#: stations within this arc of one another vote on their quarter together, mm
VOTE_MM = 1.0


def quarter_off(
    half_mm: np.ndarray,
    whole: np.ndarray,
    arc_mm: np.ndarray,
    reference: tuple[float, float],
    spared: np.ndarray,
) -> np.ndarray:
    """Whether each of a pass's stations (n,) bool lies a quarter off by the sizes of its faces:
    a near-square section (hw / hh below SQUARE_ASPECT, reference (hw, hh) mm) fits a quarter off
    as well (see the module), but a pair of faces seen whole (whole (n, 2) bool: the flanks, the
    flats) measures its half size (half_mm (n, 2) mm): the other pair's, within SIZE_SHARE of
    hw - hh, tells the quarter off (a station one face of whose other pair is seen puts its
    center hw - hh off: :func:`geometry.faces._face_centers`). Every pair a station sees whole
    must tell so; a station flags where, of the stations within VOTE_MM along arc_mm (n,) mm
    (increasing), those that tell outnumber those with a pair of their own sizes, unless it has
    one itself (a station seen from one side lies in its neighbours' quarter) or is spared (n,)
    bool."""
    hw, hh = reference
    if hw >= SQUARE_ASPECT * hh or hw <= hh:
        return np.zeros(len(arc_mm), bool)
    tol = SIZE_SHARE * (hw - hh)
    own = np.abs(half_mm - np.array([hw, hh])) < tol
    other = np.abs(half_mm - np.array([hh, hw])) < tol
    seen = whole.any(axis=1)
    tells = seen & (other | ~whole).all(axis=1)
    right = (own & whole).any(axis=1)
    score = np.r_[0, np.cumsum(tells.astype(int) - right)]
    lo = np.searchsorted(arc_mm, arc_mm - VOTE_MM)
    hi = np.searchsorted(arc_mm, arc_mm + VOTE_MM, side="right")
    return (score[hi] - score[lo] > 0) & ~right & ~spared
