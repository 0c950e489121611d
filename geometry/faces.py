"""A station's frame and center by its faces, not by its edges' arcs.

The keystone fit (:mod:`geometry.keystone`) places a section with all its points, arcs
included; but a bent wire's edges are stretched arcs, no model's circles, and a scan from one
side shows one face of a pair. So in a bend each station's frame is turned along the faces its
bend does not taper, and its center put midway between the faces of each pair, or (one face
seen) that face moved in by the half size; in a straight the model's center stands where both
faces are seen. :func:`by_faces` does both for a pass's stations.
"""

from __future__ import annotations

import numpy as np

from geometry import rows
from geometry.cuts import Cuts
from geometry.keystone import Distance, Keystones, face_positions, keystone_distance


def by_faces(
    fit: Keystones,
    q: np.ndarray,
    dist: Distance,
    sides: np.ndarray,
    tapers_sd: np.ndarray,
    reference: tuple[float, float, float],
    c: Cuts,
    flats_untapered: np.ndarray | None = None,
    pooled: int = 1,
) -> tuple[np.ndarray, Distance, np.ndarray]:
    """Turn each station's frame along the faces its bend does not taper, then move its
    center to where its faces place it (:func:`_face_turn`, :func:`_face_centers`; fit changed
    in place; reference: the straights' section (hw, hh, r) mm; flats_untapered (n,) bool: the
    bend turns about the width axis, None: the pair with the smaller taper prior). Only faces
    seen along at least half of them count (sides (n, 4): a rim of a hole is no face); pooled:
    how many stations seen whole lend a one-sided one its size (:func:`_face_centers`).
    Returns the points q (m, 2) mm in the new frames, their distances to the keystones (the
    untapered pair's taper now 0) and faces (n, 2) seen per pair."""
    r = reference[2]
    at, seen, tilt = face_positions(dist, c.sec, fit.shape, np.abs(dist.sd) < 0.06, q)
    # (in a straight the model is the wire's: all its points set the frame, a twist included)
    bent = tapers_sd.max(axis=1) > 0.05
    if flats_untapered is None:  # the pair whose taper prior is the smaller
        flats_untapered = tapers_sd[:, 0] <= tapers_sd[:, 1]
    turn = _face_turn(tilt, seen & sides, fit.shape, flats_untapered)
    fit.theta = fit.theta + turn
    ct, st = np.cos(turn)[c.sec], np.sin(turn)[c.sec]
    q = np.stack([ct * q[:, 0] + st * q[:, 1], -st * q[:, 0] + ct * q[:, 1]], axis=1)
    fit.shape[:, 2] = np.where(flats_untapered, 0.0, fit.shape[:, 2])
    fit.shape[:, 3] = np.where(flats_untapered, fit.shape[:, 3], 0.0)
    dist = keystone_distance(q, fit.shape, c.sec, r, jacobian=False)
    # only the pair a bend tapers leans: its faces' positions come from their own regression
    leaning = np.stack([flats_untapered, ~flats_untapered], 1) & bent[:, None]
    at, seen, tilt = face_positions(dist, c.sec, fit.shape, np.abs(dist.sd) < 0.06, q, leaning)
    offset, half, faces = _face_centers(
        at, seen & sides, tilt, fit.shape, reference, c, bent, pooled
    )
    cs, sn = np.cos(fit.theta), np.sin(fit.theta)
    fit.center = fit.center + np.stack(
        [cs * offset[:, 0] - sn * offset[:, 1], sn * offset[:, 0] + cs * offset[:, 1]], axis=1
    )
    fit.shape[:, :2] = np.where(faces > 0, half, fit.shape[:, :2])
    return q - rows.take(offset, c.sec), dist, faces


def _face_centers(
    at: np.ndarray,
    seen: np.ndarray,
    tilt: np.ndarray,
    shape: np.ndarray,
    reference: tuple[float, float, float],
    c: Cuts,
    bent: np.ndarray,
    pooled: int = 1,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each station's center by its faces (at, seen, tilt (n, 4): :func:`face_positions`;
    shape (n, 4) the fitted keystones): (offset (n, 2) mm from its origin, half sizes (n, 2) mm
    that go with it, faces (n, 2) int seen of the pair (flanks, flats)).

    Both faces of a pair seen: the midpoint between them in a bend (bent (n,) bool), the model's
    center in a straight (there the model is the wire's, and all its points place it). One:
    that face moved in by the half
    size, which is the reference's plus the offset the same pair shows where it is seen whole
    nearby, else the other pair's in a straight (a coating stripped or thicker goes all round;
    a running median over WINDOW_MM of the stations, pooled of them at least), or the
    reference's alone. None: 0 (the
    model's center). A face is taken where it crosses the other pair's mid line, as the faces
    lean (a keystone's flanks do): two rounds."""
    ref = np.array(reference[:2])
    tx, ty = shape[:, 2], shape[:, 3]
    # each face's lean: dx/dy of the flanks, dy/dx of the flats (model taper + own tilt)
    lean = np.stack([tilt[:, 0] - ty, tilt[:, 1] - tx, ty - tilt[:, 2], tx - tilt[:, 3]], 1)
    faces = seen[:, :2].astype(int) + seen[:, 2:]
    size = 0.5 * (at[:, :2] - at[:, 2:])
    # per axis, where it is seen whole: the same pair's nearby, else the other pair's in a
    # straight (a bend changes its across side's width alone: the keystone's mean narrowing
    # says nothing of the side in its plane)
    grown = np.where(faces == 2, size - ref, np.nan)
    same = np.stack([_running_nanmedian(grown[:, k], c.spacing_mm, pooled) for k in (0, 1)], 1)
    straight = np.where(bent[:, None], np.nan, grown)
    other = np.stack(
        [_running_nanmedian(straight[:, 1 - k], c.spacing_mm, pooled) for k in (0, 1)], 1
    )
    half = ref + np.nan_to_num(np.where(np.isfinite(same), same, other))
    offset = np.zeros((len(at), 2))
    for _ in range(2):
        for axis in (1, 0):
            plus, minus = seen[:, axis], seen[:, axis + 2]
            shift = offset[:, 1 - axis, None]
            p_at = at[:, axis] + lean[:, axis] * shift[:, 0]
            m_at = at[:, axis + 2] + lean[:, axis + 2] * shift[:, 0]
            offset[:, axis] = np.select(
                [plus & minus & ~bent, plus & minus, plus, minus],
                [0.0, 0.5 * (p_at + m_at), p_at - half[:, axis], m_at + half[:, axis]],
                0.0,
            )
    halves = np.where(faces == 2, size, half)
    return offset, halves, faces


def _face_turn(
    tilt: np.ndarray, seen: np.ndarray, shape: np.ndarray, flats_untapered: np.ndarray
) -> np.ndarray:
    """The turn (n,) rad that lays each station's frame along the faces its bend does not
    taper (the flats in a straight or an h bend, the flanks in a w bend: flats_untapered (n,)
    bool), from their tilts against their model lines (tilt, seen (n, 4)) and the
    model's tapers (shape (n, 4)); 0 where none of them was seen. The edges' arcs of a bent wire
    are no model's, and a fit that sees one flat and one flank trades the frame's turn against
    the faces' tapers."""
    tx, ty = shape[:, 2], shape[:, 3]
    flats = np.stack([tilt[:, 1] - tx, tx - tilt[:, 3]], 1), seen[:, [1, 3]]
    flanks = np.stack([ty - tilt[:, 0], tilt[:, 2] - ty], 1), seen[:, [0, 2]]
    turn = np.zeros(len(tilt))
    for (t, ok), use in (
        (flats, flats_untapered),
        (flanks, ~flats_untapered),
    ):
        n = ok.sum(axis=1)
        mean = np.where(n > 0, (t * ok).sum(axis=1) / np.maximum(n, 1), 0.0)
        turn = np.where(use, mean, turn)
    return np.clip(turn, -0.15, 0.15)


#: stations whose offsets pool into a one-sided station's size, mm of wire, and (in the last
#: pass) how many of them must see both faces of the pair: one station that takes a hole's rim
#: or a seam's lip for a face sets no size there (earlier passes take any one: their course
#: is refined again, and a tight bend seen from one side may hold a single such station)
WINDOW_MM = 3.0
MIN_POOLED = 3


def _running_nanmedian(values: np.ndarray, spacing_mm: float, min_count: int = 1) -> np.ndarray:
    """values (n,) of consecutive stations spacing_mm apart (NaN: none) as a running median over
    WINDOW_MM, NaN where the window holds fewer than min_count (keeps a step such as a stripped
    end's)."""
    half = max(int(round(0.5 * WINDOW_MM / spacing_mm)), 1)
    pad = np.pad(values, half, mode="constant", constant_values=np.nan)
    windows = np.lib.stride_tricks.sliding_window_view(pad, 2 * half + 1)
    out = np.full(len(values), np.nan)
    ok = np.isfinite(windows).sum(axis=1) >= min(min_count, len(values))
    if ok.any():
        out[ok] = np.nanmedian(windows[ok], axis=1)
    return out
