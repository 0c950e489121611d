"""The passes of the centerline's refinement (paper 4.3.1, steps 3 to 7 and 9), one cut at a time.

Box passes (:func:`box_pass`) place bounding boxes only: the guess's cuts are too oblique for a
section model. Section passes (:func:`section_pass`) fit every station's keystone
(:mod:`geometry.keystone`: pose and shape, the nominal or the straights' section as a weak
prior), update the straights' reference section (step 6), keep the cuts that are sections (step
4) and find the legs' ends (step 9). The first section pass starts from the boxes
(:func:`first_start`), a later one from the previous pass's stations (:func:`next_start`); what
a pass hands to the next is a :class:`Carry`.

A section is ``(hw, hh, r)``: half width, half height, edge radius, mm, width >= height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from geometry.bend_axes import QUARTER, quarter_off, quarter_turns, section_angles
from geometry.contour_coverage import Coverage, coverage
from geometry.course import fill_gaps, in_line, on_course
from geometry.curve import arc_length
from geometry.cuts import Cuts
from geometry.errors import NominalWireNeeded, ScanError
from geometry.faces import MIN_POOLED, by_faces
from geometry.keystone import (
    Distance,
    Keystones,
    fit_edge_radius,
    fit_keystones,
    frame_points,
    keystone_distance,
    taper_sd,
)
from geometry.leg_ends import arc_of, leg_end, trimmed_ends
from geometry.section import (
    fit_ideal_section,
    fit_poses_from_boxes,
    to_section_frame,
    toward_unseen,
)
from geometry.smoothing import savgol
from geometry.spikes import spike_free_boxes

Section = tuple[float, float, float]

#: a cut is a section only when this share of its contour is seen (the coverage contract)
MIN_SECTION_COVERAGE = 0.3
#: a cut counts as a straight's for the reference section below this curvature, 1/mm
STRAIGHT_KAPPA = 0.02
DIMENSIONS = ("width_mm", "height_mm")
#: how far from the polyline's ends a cut may meet an end face, mm
END_ZONE_MM = 8.0
#: Tukey clips (mm) of the Gauss-Newton steps: the first section pass (from the boxes), later
#: ones (from the last pass's stations), the final one
FIRST_CLIPS = (0.5, 0.25, 0.1, 0.06)
NEXT_CLIPS = (0.3, 0.12, 0.06)
FINAL_CLIPS = (0.12, 0.06)


@dataclass
class Carry:
    """What a pass hands to the next: the centerline polyline poly (k, 3) mm (ends included),
    alive (m,) bool (surface samples still taken as the wire's), the good cuts' samples (j, 3)
    mm, width axes (j, 3) and shapes (j, 4) that start the next pass's stations, the typical
    half box (hw, hh) mm of the last box pass, the reference section once a section pass has
    made it, the nominal section (or None) and the dimensions taken from it."""

    poly: np.ndarray
    alive: np.ndarray
    cut_samples: np.ndarray | None = None
    cut_a_w: np.ndarray | None = None
    cut_shape: np.ndarray | None = None
    half_box_mm: tuple[float, float] | None = None
    reference: Section | None = None
    nominal: Section | None = None
    from_nominal: tuple[str, ...] = ()


@dataclass
class Start:
    """Where a section pass starts: the stations' poses and shapes, the reference section, the
    Tukey clips (mm) of its Gauss-Newton steps, whether the pass refits the edge radius
    (not from the boxes: the first poses are too rough for it) and whether it is the last."""

    stations: Keystones
    reference: Section
    clips_mm: tuple[float, ...]
    fit_radius: bool = True
    last: bool = False


@dataclass
class SectionPass:
    """A section pass's cuts: samples (n, 3) mm spacing_mm apart, their fitted keystones, centers
    (n, 3) mm, width axes a_w (n, 3), valid (n,) bool, fitted (n,) bool the valid ones and the
    sections whose centers the course check dropped, coverage; flank_sums (n, 2, 5): per
    station the sums (1, y, y^2, |x|, |x| y) of the points on the flanks (row 0, y toward the
    curvature center in the height direction) and (1, x, x^2, |y|, |y| x) on the flats (row 1,
    x toward it in the width direction), mm (the last pass's only, as the stations' figures;
    (0, 2, 5) before); profile (k, 3): the last pass's points near their
    contours (station, x, y toward the curvature center) mm, for :mod:`geometry.mid_plane`, and
    profile_axes (n, 2, 3) the directions of its x and y per station (:meth:`Cuts.toward_axes`); the
    reference section and its rms (mm) and which
    dimensions came from the nominal; the leg ends (start, end) (3,) mm; the next polyline poly
    (k, 3) mm; dropped: rows of the cloud found off the wire's contour."""

    samples: np.ndarray
    spacing_mm: float
    fit: Keystones
    centers: np.ndarray
    a_w: np.ndarray
    valid: np.ndarray
    fitted: np.ndarray
    coverage: Coverage
    flank_sums: np.ndarray
    profile: np.ndarray
    profile_axes: np.ndarray
    reference: Section
    section_rms_mm: float
    from_nominal: tuple[str, ...]
    ends: tuple[np.ndarray, np.ndarray]
    poly: np.ndarray
    dropped: np.ndarray


def reach_mm(box: bool, carry: Carry) -> float:
    """How far from its centerline sample a surface sample may lie to enter a cut, mm."""
    if box:
        return 6.0
    if carry.reference is not None:
        return math.hypot(carry.reference[0], carry.reference[1]) + 0.6
    assert carry.half_box_mm is not None  # a box pass came first
    size = carry.half_box_mm if carry.nominal is None else carry.nominal[:2]
    return math.hypot(*size) + 1.0


def finest_spacing(spacing_mm: float, section: Section, poly: np.ndarray, n_points: int) -> float:
    """A section must hold a ring of surface samples: no thinner than 1.5 x their spacing, mm."""
    perimeter = 4.0 * (section[0] + section[1])
    length = float(np.sum(np.linalg.norm(np.diff(poly, axis=0), axis=1)))
    return max(spacing_mm, 1.5 * math.sqrt(perimeter * length / max(n_points, 1)))


def _box_section(ext: np.ndarray, cnt: np.ndarray, name: str) -> tuple[np.ndarray, float, float]:
    """Cuts with enough points (n,) bool and the typical half box (hw, hh) mm of the boxes'
    extents ext (n, 2) mm: a tilted cut or noise only enlarges a box, so a low percentile
    (step 6). ScanError when the boxes are no wire's."""
    good = cnt >= 10
    if good.sum() < 5:
        raise ScanError(f"{name}: no usable cross-sections; this is no wire")
    hw0, hh0 = 0.5 * np.percentile(ext[good], 25, axis=0)
    if not (0.3 < hh0 and hw0 < 12.0):
        raise ScanError(f"{name}: cross-section {2 * hw0:.2f} x {2 * hh0:.2f} mm is no wire")
    return good, float(hw0), float(hh0)


def _boxes(c: Cuts) -> tuple[Cuts, tuple[np.ndarray, ...]]:
    """The cuts without the spikes that hold their boxes' sides (:mod:`geometry.spikes`) and
    their boxes (:func:`geometry.section.box_poses`)."""
    keep, boxes = spike_free_boxes(c.uv, c.sec, c.n_sec)
    return replace(c, uv=c.uv[keep], sec=c.sec[keep], index=c.index[keep]), boxes


def box_pass(c: Cuts, carry: Carry, name: str) -> Carry:
    """Boxes only: their centers, smoothed, and the legs' ends give the next polyline."""
    c, (center, theta, ext, cnt) = _boxes(c)
    valid, hw0, hh0 = _box_section(ext, cnt, name)
    # an oblique cut (a corner the guess cuts short) has a box far larger than the wire's
    valid &= ~((ext[:, 0] > 1.6 * 2 * hw0) | (ext[:, 1] > 1.6 * 2 * hh0))
    if carry.nominal is not None:
        # a section seen from one side: its box lies toward what was seen; a box short of
        # the wire along both sides (a corner's patch) shows too little to place it at all
        # (bridged instead)
        size = (2.0 * carry.nominal[0], 2.0 * carry.nominal[1])
        center = toward_unseen(c.uv, c.sec, center, theta, ext, size)
        patch = (ext[:, 0] < 0.75 * size[0]) & (ext[:, 1] < 0.75 * size[1])
        strip = patch & (ext[:, 1] <= 0.25 * size[1])
        valid &= ~(patch & ~strip)
        # so is a face's strip (a box thin across: its center sits on that face and laid a
        # paper part's bend 1.7 mm off), between placed boxes only: a strip at an end of
        # the course has nothing to bridge it from (bridging it moved a leg's end)
        valid &= ~(strip & _between(valid & ~strip))
    centers = c.centers(center)
    iv = np.flatnonzero(valid)
    if len(iv) > 9:
        # box centers are coarse: a quadratic over ~4 mm keeps arcs and calms the noise
        win = min(max(int(round(2.0 / c.spacing_mm)) * 2 + 1, 5), (len(iv) // 2) * 2 - 1)
        centers[iv] = savgol(centers[iv], win, 2)
    vc = fill_gaps(c.samples, centers, valid)
    reach = math.hypot(hw0, hh0) + 0.5
    poly = np.concatenate(
        [leg_end(vc[::-1], c.points, reach)[None], vc, leg_end(vc, c.points, reach)[None]]
    )
    return Carry(
        poly, carry.alive, c.samples, c.width_axes(theta), None, (hw0, hh0), None, carry.nominal
    )


def _between(placed: np.ndarray) -> np.ndarray:
    """(n,) bool: the cuts strictly between the first and the last placed (n,) bool one."""
    out = np.zeros_like(placed)
    ids = np.flatnonzero(placed)
    if len(ids):
        out[ids[0] + 1 : ids[-1]] = True
    return out


def first_start(c: Cuts, nominal: Section | None, name: str) -> tuple[Start, np.ndarray]:
    """The first section pass starts from boxes: the section is the nominal, or (none given)
    the boxes' percentiles refined once by a rounded-rectangle fit on the poses fitted from
    either axis. Returns the start and the good boxes' extents (k, 2) mm."""
    c, (center, theta, ext, cnt) = _boxes(c)
    good, hw0, hh0 = _box_section(ext, cnt, name)
    start: Section = nominal if nominal is not None else (hw0, hh0, 0.35 * hh0)
    center, theta = fit_poses_from_boxes(c.uv, c.sec, c.n_sec, start, center, theta, ext)
    if nominal is None:
        q = to_section_frame(c.uv, center, theta, c.sec)
        start = fit_ideal_section(q[good[c.sec]], *start)[:3]
        if start[1] > start[0]:
            start = (start[1], start[0], start[2])
        if start[1] > 0.7 * start[0]:
            # once more with the fitted section: a near-square wire needs the exact aspect
            center, theta = fit_poses_from_boxes(c.uv, c.sec, c.n_sec, start, center, theta)
    shape = np.tile([start[0], start[1], 0.0, 0.0], (c.n_sec, 1))
    theta, shape = _course_start(c, theta, shape, good)
    stations = Keystones(center, theta, shape, np.zeros(c.n_sec), np.zeros(c.n_sec, int))
    return Start(stations, start, FIRST_CLIPS, fit_radius=False), ext[good]


def next_start(c: Cuts, carry: Carry, final: bool) -> Start:
    """A later section pass starts each cut's angle and shape from the nearest good cut of the
    last pass (its width axis projected into the new plane) and its center at the cut's sample
    (good to ~0.05 mm now: points far off the contour never get weight), each angle in the
    course's quarter and in a bend along its axis (:func:`_course_start`)."""
    assert carry.reference is not None and carry.cut_samples is not None
    assert carry.cut_a_w is not None and carry.cut_shape is not None
    gap, j = cKDTree(carry.cut_samples).query(c.samples, k=1)
    theta0, shape = _course_start(
        c, c.angles_of(carry.cut_a_w[j]), carry.cut_shape[j], gap < c.spacing_mm
    )
    zero = Keystones(np.zeros((c.n_sec, 2)), theta0, shape, np.zeros(0), np.zeros(0))
    return Start(zero, carry.reference, FINAL_CLIPS if final else NEXT_CLIPS, last=final)


#: a leg's end may be stripped of its coating (for its weld) this far, mm: both half sizes less
#: by the coating's thickness, which on a near-square wire is the other half size (3.00 x 2.80
#: wire: its stations there flagged a quarter off in every pass)
STRIPPED_MM = 10.0


def next_frames(p: SectionPass, t: np.ndarray, quarters: bool) -> tuple[np.ndarray, np.ndarray]:
    """The width axes (j, 3) and shapes (j, 4) of a pass's j valid stations that start the next
    pass (t (n, 3): the tangents of all its cuts). quarters (after the first section pass only):
    the stations of a near-square section whose faces say they lie a quarter off
    (:func:`geometry.bend_axes.quarter_off`; clear of the legs' stripped ends) turned a quarter
    about their tangents. The first pass starts from boxes, and a stretch it fits a quarter off
    survives the course's quarters (between gaps of a straight a stretch keeps its own) with its
    centers hw - hh off; a later pass starts from the last one's frames, and a station that
    tells the other quarter again after its turn is one whose sizes cannot tell (3.00 x 2.80
    wire, aspect 1.07: turned in every pass)."""
    v = p.valid
    a_w, shape = p.a_w[v], p.fit.shape[v]
    if not quarters:
        return a_w, shape
    sides = p.coverage.sides[v]
    whole = np.stack([sides[:, 0] & sides[:, 2], sides[:, 1] & sides[:, 3]], 1)
    arc = arc_length(p.samples)
    ends = (arc_of(p.samples, p.ends[0]) + STRIPPED_MM, arc_of(p.samples, p.ends[1]) - STRIPPED_MM)
    arc = arc[v]
    spared = (arc < ends[0]) | (arc > ends[1])
    off = quarter_off(shape[:, :2], whole, arc, p.reference[:2], spared)
    a_w[off] = np.cross(t[v][off], a_w[off])
    shape[off] = quarter_turns(np.zeros(off.sum()), np.full(off.sum(), QUARTER), shape[off])
    return a_w, shape


def _course_start(
    c: Cuts, theta: np.ndarray, shape: np.ndarray, seen: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The start angles (n,) rad and shapes (n, 4) of a pass's stations from theta and shape,
    in the quarter the course says (:func:`geometry.bend_axes.section_angles`: a straight's
    stations in the quarter most of them fit, a bend's along its own axis; seen (n,) bool: the
    stations that were fitted), the shapes turned with them. A section seen from one side fits
    turned by a quarter as well, and from there a pass keeps it."""
    turned = section_angles(_turning(c), c.t, c.e1, c.e2, theta, seen, c.spacing_mm)
    return turned, quarter_turns(theta, turned, shape)


def _prior(section: Section) -> np.ndarray:
    """The prior's mean shape (4,) of a reference section: its sizes, no taper."""
    return np.array([section[0], section[1], 0.0, 0.0])


def section_pass(
    c: Cuts, s: Start, final: bool, off_mm: float, nominal: Section | None, name: str
) -> SectionPass:
    """Keystones (pose and shape), coverage, the reference section of the straights (step 6,
    every pass: it converges along with the centerline), the points off the contour (farther
    than off_mm), the valid cuts and the legs' ends (step 9)."""
    r = s.reference[2]
    a_w = c.width_axes(s.stations.theta)
    turning = _turning(c)
    sd = taper_sd(turning, a_w, np.cross(c.t, a_w), s.reference[:2], c.spacing_mm)
    prior = _prior(s.reference)
    result = fit_keystones(c.uv, c.sec, c.n_sec, r, s.stations, prior, sd, s.clips_mm)
    fit, q, dist = result.stations, result.q, result.dist
    # what was seen: points near the contour (a bent wire's edges are no model's arcs)
    cov = coverage(dist, c.sec, fit.shape, r, np.abs(dist.sd) < 0.15)
    reference, from_nominal = _reference(c, fit, q, dist, cov, s, nominal, final, name)
    # the frame and center by the faces (mid-width between the flanks, mid-height between the
    # flats), not by the edges' arcs
    h_bend = _h_bend(turning, c.width_axes(fit.theta), c.t, c.spacing_mm)
    pooled = MIN_POOLED if s.last else 1
    q, dist, faces = by_faces(fit, q, dist, cov.sides, sd, s.reference, c, h_bend, pooled)
    inlier = np.abs(dist.sd) < 0.06
    # a station that sees no face across one of its axes, nor a face along it bounded by both
    # of its arcs, cannot place its center there
    placed = ((faces > 0) | cov.bounded()).all(axis=1) | (cov.fraction >= 0.7)
    valid = _valid_cuts(c, fit, dist.sd, cov, r) & placed
    if valid.sum() < 10:
        raise ScanError(_few_sections_reason(cov, name))
    valid &= in_line(fit.theta, valid, c.spacing_mm)
    centers = c.centers(fit.center)
    fitted = valid.copy()  # sections, some of them off the course
    valid = on_course(centers, valid, c.spacing_mm)
    a_w = c.width_axes(fit.theta)
    lo, hi = np.flatnonzero(valid)[[0, -1]]
    filled = fill_gaps(c.samples, centers, valid)
    vc, ends = trimmed_ends(filled, a_w[lo : hi + 1], c.points, reference, final=s.last)
    rms = float(np.sqrt(np.mean(fit.rms[valid] ** 2)))
    return SectionPass(
        samples=c.samples,
        spacing_mm=c.spacing_mm,
        fit=fit,
        centers=centers,
        a_w=a_w,
        valid=valid,
        fitted=fitted,
        coverage=cov,
        flank_sums=_flank_sums(c, fit, q, dist, inlier) if s.last else np.zeros((0, 2, 5)),
        profile=_profile(c, fit, q, np.abs(dist.sd) < 0.15) if s.last else np.zeros((0, 3)),
        profile_axes=c.toward_axes(fit.theta),
        reference=reference,
        section_rms_mm=rms,
        from_nominal=from_nominal,
        ends=ends,
        poly=np.concatenate([ends[0][None], vc, ends[1][None]]),
        # points well off their section's contour are no wire surface: dropped for good
        dropped=c.index[np.abs(dist.sd) > off_mm],
    )


def _turning(c: Cuts, half_mm: float = 1.5) -> np.ndarray:
    """The curvature vectors (n, 3) 1/mm of the cuts' course as the turning of its tangent over
    +-half_mm: which axis a bend turns about (and so which pair of faces it tapers) is the
    course's, not the last pass's wobbles (a tight bend seen from one side is placed station
    by station only to a few hundredths of a mm, and its local curvature points anywhere)."""
    h = max(int(round(half_mm / c.spacing_mm)), 1)
    t = np.pad(c.t, ((h, h), (0, 0)), mode="edge")
    return (t[2 * h :] - t[: -2 * h]) / (2 * h * c.spacing_mm)


def _h_bend(
    turning: np.ndarray, a_w: np.ndarray, t: np.ndarray, spacing_mm: float, reach_mm: float = 2.0
) -> np.ndarray:
    """(n,) bool: the course turns about the width axis a_w (n, 3) (an h bend, which tapers
    the flanks and keeps the flats) rather than about the height axis, by the components of
    turning (n, 3) 1/mm (:func:`_turning`) averaged over +-reach_mm (a station's axes wobble)."""
    k = np.stack([np.abs(np.sum(turning * a_w, 1)), np.abs(np.sum(turning * np.cross(t, a_w), 1))])
    half = max(int(round(reach_mm / spacing_mm)), 1)
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    mean = np.stack([np.convolve(np.pad(row, half, mode="edge"), kernel, "valid") for row in k])
    return mean[1] >= mean[0]


def _few_sections_reason(cov: Coverage, name: str) -> str:
    """Why a pass found fewer than 10 sections: too little of the contours seen, or no fit."""
    seen = float(np.median(cov.fraction)) if len(cov.fraction) else 0.0
    if seen < MIN_SECTION_COVERAGE:
        return (
            f"{name}: {math.floor(100 * seen)} % of the wire's section seen, "
            f"{100 * MIN_SECTION_COVERAGE:.0f} % needed"
        )
    return f"{name}: the sections do not fit a rectangular wire"


def _reference(
    c: Cuts,
    fit: Keystones,
    q: np.ndarray,
    dist: Distance,
    cov: Coverage,
    start: Start,
    nominal: Section | None,
    final: bool,
    name: str,
) -> tuple[Section, tuple[str, ...]]:
    """The straights' section (hw, hh, r) mm: each half size the median over the straight
    stations that see both of its sides; one never seen is the nominal's (or, before the final
    pass, the start's; in the final pass without a nominal: ScanError). The edge radius is
    fitted on the straight stations' corners (when the start says so), off the fit's points q
    (m, 2) mm in the stations' frames and their distances dist."""
    previous = start.reference
    straight = (np.linalg.norm(c.curvature, axis=1) < STRAIGHT_KAPPA) & (fit.inliers >= 8)
    sizes, from_nominal = [], []
    for dim, seen in (
        (0, cov.sides[:, 0] & cov.sides[:, 2]),
        (1, cov.sides[:, 1] & cov.sides[:, 3]),
    ):
        sel = straight & seen
        if sel.sum() >= max(5, 0.05 * straight.sum()):
            sizes.append(float(np.median(fit.shape[sel, dim])))
        elif nominal is not None:
            sizes.append(nominal[dim])
            from_nominal.append(DIMENSIONS[dim])
        elif not final:
            sizes.append(previous[dim])
        else:
            what = ("width", "height")[dim]
            raise NominalWireNeeded(
                f"{name}: the wire's {what} is never seen whole (a scan from one side?); "
                "the nominal wire is needed to measure it"
            )
    pts = straight[c.sec]
    k = Keystones(fit.center, fit.theta, fit.shape, fit.rms, fit.inliers)
    r = previous[2]
    if start.fit_radius and pts.sum() > 200:
        r = fit_edge_radius(q[pts], dist.feature[pts], c.sec[pts], k, cov.sides, r)
    return (sizes[0], sizes[1], r), tuple(from_nominal)


def _valid_cuts(c: Cuts, fit: Keystones, res: np.ndarray, cov: Coverage, r: float) -> np.ndarray:
    """Cuts (n,) bool that are sections (step 4): the fit encloses the sample (the previous
    centroid), has enough inliers and a small rms, enough of its contour is seen, and (near the
    legs' ends) no end face shows inside the contour (res (m,) mm: the points' signed
    distances)."""
    # a cut through an end face sees points inside the contour: no section (elsewhere points
    # inside are spikes, which the robust fit ignores)
    deep = np.bincount(c.sec, weights=(res < -0.1).astype(float), minlength=c.n_sec)
    deep_frac = deep / np.maximum(np.bincount(c.sec, minlength=c.n_sec), 1)
    arc = np.arange(c.n_sec) * c.spacing_mm
    near_end = (arc < END_ZONE_MM) | (arc > arc[-1] - END_ZONE_MM)
    deep_frac = np.where(near_end, deep_frac, 0.0)
    ids = np.arange(c.n_sec)
    q0 = frame_points(np.zeros((c.n_sec, 2)), fit.center, fit.theta, ids)[0]
    inside = keystone_distance(q0, fit.shape, ids, r, jacobian=False, positions=False).sd < -0.1
    nin = fit.inliers
    med = np.median(nin[nin > 0]) if np.any(nin > 0) else 0
    return (
        inside
        & (nin >= max(8, 0.3 * med))
        & (fit.rms < 0.08)
        & (deep_frac < 0.05)
        & (cov.fraction >= MIN_SECTION_COVERAGE)
    )


def _profile(c: Cuts, fit: Keystones, q: np.ndarray, near: np.ndarray) -> np.ndarray:
    """The points near their contours (near (m,) bool) as rows (station, x, y) (k, 3) mm, x and
    y toward the curvature center (see :class:`SectionPass`)."""
    s_w, s_h = c.toward_center(fit.theta)
    return np.stack([c.sec, q[:, 0] * s_w, q[:, 1] * s_h], axis=1)[near]


def _flank_sums(c: Cuts, fit: Keystones, q: np.ndarray, dist, inlier: np.ndarray) -> np.ndarray:
    """Regression sums (n_sec, 2, 5) of the points on the flats of the flanks and of the top and
    bottom (see :class:`SectionPass`), oriented toward the curvature center, so that stations
    pool across a bend whatever the sign of their axes."""
    s_w, s_h = c.toward_center(fit.theta)
    mid = inlier & (dist.along > 0.1) & (dist.along < 0.9)
    out = np.zeros((c.n_sec, 2, 5))
    for row, (sel, along, across) in enumerate(
        (
            (mid & (dist.feature % 2 == 0) & (dist.feature < 4), q[:, 1] * s_h, np.abs(q[:, 0])),
            (mid & (dist.feature % 2 == 1) & (dist.feature < 4), q[:, 0] * s_w, np.abs(q[:, 1])),
        )
    ):
        ss, u, v = c.sec[sel], along[sel], across[sel]
        for col, w in enumerate((np.ones_like(u), u, u * u, v, v * u)):
            out[:, row, col] = np.bincount(ss, weights=w, minlength=c.n_sec)
    return out
