"""The centerline of a scanned wire (paper 4.3.1, steps 2 to 9).

2. Graph guess (:mod:`geometry.graph_guess`): geodesic distance on a voxel graph of the surface
   gives an ordered first centerline.
3./4. Sections normal to the current tangent (:mod:`geometry.cuts`): every surface sample
   belongs to its nearest centerline sample and is unbent into its plane. A station's center is
   the mid-width, mid-height point of its keystone (:mod:`geometry.keystone`); a cut whose fit
   does not enclose the previous centroid, or shows too little of its contour, is no section.
5. Refinement with an exponentially growing number of sections and points (:data:`SCHEDULE`).
6. The straights' section from the stations that see both sides of a dimension (else the
   nominal wire's), and the edge radius from their corners.
7. The orientation of every section (width axis a_w, height axis a_h = t x a_w).
8. An interpolating cubic spline through the kept section centers (it smooths nothing); a gap
   longer than 1 mm whose sides are in line is bridged first by a cubic tangent to them
   (:func:`geometry.course.bridge_straight_gaps`): the spline alone carries the curvature of
   the centers at its ends across it.
9. End sections closer than END_TRIM_MM to the end face are replaced by the leg's tangent line;
   the end itself is where the surface samples along that line stop (:mod:`geometry.leg_ends`).

:func:`refine` runs the schedule as named passes (:mod:`geometry.passes`): box passes, then
section passes, the first started from the boxes, each later one from the previous pass's
stations (after the first, a near-square section's stations turned a quarter where the faces
they see whole say so: :func:`geometry.passes.next_frames`); end finishing (:func:`_finish`:
spline, rebuilt ends, the stations' figures on the final centerline) takes the last section
pass's result.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from geometry.bend_axes import continuous_angles
from geometry.course import bridge_straight_gaps
from geometry.curve import arc_length, derivatives, transport_frame
from geometry.cuts import cut
from geometry.errors import ScanError
from geometry.graph_guess import initial_guess
from geometry.io import VoxelGraph
from geometry.leg_ends import END_TRIM_MM, arc_of, rebuild_ends
from geometry.passes import (
    Carry,
    Section,
    SectionPass,
    box_pass,
    finest_spacing,
    first_start,
    next_frames,
    next_start,
    reach_mm,
    section_pass,
)
from geometry.timing import timed

#: refinement schedule: (section spacing mm, surface samples used); exponentially denser
SCHEDULE = (
    (2.0, 20_000),
    (1.0, 20_000),
    (1.0, 16_000),
    (1.0, 20_000),
    (0.5, 40_000),
    (0.25, 80_000),
)
#: the first passes place boxes only (their cuts are too oblique for the section model); the
#: second one already unbends about the first one's curvature, which tight bends need
N_BOX_PASSES = 2
BOX_SLAB_MM = 0.35


@dataclass
class Stations:
    """The final pass's stations (k of them) on the finished centerline: arc_mm (k,) their
    position along it, valid (k,) bool, coverage (k,) the share of the contour seen, sides_seen
    (k, 2) int how many of the two flanks / flats were seen, half_sizes_mm (k, 2) (hw, hh),
    flank_sums (k, 2, 5) the regression sums of :class:`geometry.passes.SectionPass` (oriented
    toward the curvature center, so they do not change when the centerline is reversed), its
    profile (j, 3): the points near their contours (station, x, y), mm, the directions of those
    x and y, profile_axes (k, 2, 3), the stations' centers_mm (k, 3) and fitted (k,) bool: the
    valid ones and the sections whose centers the course check dropped (their points are where
    they are)."""

    arc_mm: np.ndarray
    valid: np.ndarray
    coverage: np.ndarray
    sides_seen: np.ndarray
    half_sizes_mm: np.ndarray
    flank_sums: np.ndarray
    profile: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    profile_axes: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    centers_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    fitted: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))

    def reversed(self, length_mm: float) -> Stations:
        """The same stations from the other end of a centerline length_mm long."""
        return Stations(
            arc_mm=length_mm - self.arc_mm[::-1],
            valid=self.valid[::-1].copy(),
            coverage=self.coverage[::-1].copy(),
            sides_seen=self.sides_seen[::-1].copy(),
            half_sizes_mm=self.half_sizes_mm[::-1].copy(),
            flank_sums=self.flank_sums[::-1].copy(),
            profile=np.column_stack(
                [len(self.arc_mm) - 1 - self.profile[:, 0], self.profile[:, 1:]]
            ),
            profile_axes=self.profile_axes[::-1].copy(),
            centers_mm=self.centers_mm[::-1].copy(),
            fitted=self.fitted[::-1].copy(),
        )


@dataclass
class WireCenterline:
    """Refined centerline with section orientations, ordered from one end to the other.

    points_mm (n, 3): section centers (ends rebuilt). arc_mm (n,). tangents (n, 3) unit.
    a_w, a_h (n, 3): width and height axes (a_h = t x a_w). e1, e2 (n, 3): rotation-minimizing
    reference frame, theta_rad (n,) angle of the width axis from e1 about t (unwrapped mod pi,
    quarter steps taken out: :func:`geometry.bend_axes.continuous_angles`).
    curvature (n, 3): curvature vectors 1/mm. valid (n,): a measured section (not rebuilt).
    rms_mm (n,): fit residual. width_mm, height_mm, edge_radius_mm: the straights' section as
    scanned; from_nominal: the dimensions a scan never showed whole, taken from the nominal
    wire. stations: the final pass's stations (:class:`Stations`).
    stage_seconds: wall seconds of the refinement's passes ("pass<k>_<spacing>mm") and of the
    final spline and end reconstruction ("spline_ends").
    """

    points_mm: np.ndarray
    arc_mm: np.ndarray
    tangents: np.ndarray
    a_w: np.ndarray
    a_h: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    theta_rad: np.ndarray
    curvature: np.ndarray
    valid: np.ndarray
    rms_mm: np.ndarray
    width_mm: float
    height_mm: float
    edge_radius_mm: float
    section_rms_mm: float
    box_extents_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    spline: object = None
    off_fraction: float = 0.0  # surface samples dropped as off the wire's contour
    stage_seconds: dict[str, float] = field(default_factory=dict)  # wall seconds per pass
    from_nominal: tuple[str, ...] = ()
    stations: Stations | None = None

    @property
    def length_mm(self) -> float:
        return float(self.arc_mm[-1])

    def reversed(self) -> WireCenterline:
        """The same centerline traversed from the other end (tangents and e2 flip)."""
        L = self.arc_mm[-1]
        # a_w keeps its direction; a_h = t x a_w flips with t; theta about -t changes sign
        return WireCenterline(
            points_mm=self.points_mm[::-1].copy(),
            arc_mm=(L - self.arc_mm[::-1]).copy(),
            tangents=-self.tangents[::-1],
            a_w=self.a_w[::-1].copy(),
            a_h=-self.a_h[::-1],
            e1=self.e1[::-1].copy(),
            e2=-self.e2[::-1],
            theta_rad=-self.theta_rad[::-1],
            curvature=self.curvature[::-1].copy(),
            valid=self.valid[::-1].copy(),
            rms_mm=self.rms_mm[::-1].copy(),
            width_mm=self.width_mm,
            height_mm=self.height_mm,
            edge_radius_mm=self.edge_radius_mm,
            section_rms_mm=self.section_rms_mm,
            box_extents_mm=self.box_extents_mm,
            spline=None,
            off_fraction=self.off_fraction,
            stage_seconds=dict(self.stage_seconds),
            from_nominal=self.from_nominal,
            stations=None if self.stations is None else self.stations.reversed(float(L)),
        )


# --------------------------------------------------------------------------- steps 3-9
def refine(
    points: np.ndarray,
    guess: np.ndarray,
    name: str = "scan",
    schedule: tuple[tuple[float, int], ...] = SCHEDULE,
    nominal: Section | None = None,
) -> WireCenterline:
    """Refine the guess (k, 3) against the surface samples (m, 3) -> :class:`WireCenterline`.

    schedule: (section spacing mm, samples used) per pass; the first N_BOX_PASSES place boxes
    only, at least one section pass follows. nominal: the wire's section as scanned (hw, hh, r)
    mm, or None (then every dimension must be seen whole somewhere). The passes' wall seconds
    go to ``stage_seconds``.
    """
    if len(schedule) <= N_BOX_PASSES:
        raise ValueError(f"the schedule needs a section pass after its {N_BOX_PASSES} box passes")
    stages: dict[str, float] = {}
    perm = np.random.default_rng(12345).permutation(len(points))
    carry = Carry(poly=guess, alive=np.ones(len(points), bool), nominal=nominal)
    box_ext = np.zeros((0, 2))
    result: SectionPass | None = None
    for pass_no, (spacing, n_pts) in enumerate(schedule):
        with timed(stages, f"pass{pass_no}_{spacing:g}mm"):
            index = perm[:n_pts] if n_pts < len(points) else np.arange(len(points))
            index = index[carry.alive[index]]
            if pass_no == len(schedule) - 1 and carry.reference is not None:
                spacing = finest_spacing(spacing, carry.reference, carry.poly, len(index))
            box = pass_no < N_BOX_PASSES
            # box passes: thin slabs, so that a cut through a tight bend stays a section
            cuts = cut(
                points,
                index,
                carry.poly,
                spacing,
                reach_mm(box, carry),
                BOX_SLAB_MM if box else None,
                curved=pass_no > 0,
            )
            if box:
                carry = box_pass(cuts, carry, name)
                continue
            if carry.reference is None:
                start, box_ext = first_start(cuts, nominal, name)
            else:
                start = next_start(cuts, carry, pass_no == len(schedule) - 1)
            off_mm = 0.6 if pass_no == N_BOX_PASSES else 0.2
            result = section_pass(cuts, start, pass_no > N_BOX_PASSES, off_mm, nominal, name)
            alive = carry.alive.copy()
            alive[result.dropped] = False
            cut_a_w, cut_shape = next_frames(result, cuts.t, pass_no == N_BOX_PASSES)
            carry = Carry(
                poly=result.poly,
                alive=alive,
                cut_samples=result.samples[result.valid],
                cut_a_w=cut_a_w,
                cut_shape=cut_shape,
                reference=result.reference,
                nominal=nominal,
                from_nominal=result.from_nominal,
            )
    assert result is not None
    with timed(stages, "spline_ends"):
        cl = _finish(result, box_ext, float(1.0 - carry.alive.mean()), name)
    cl.stage_seconds = stages
    return cl


# --------------------------------------------------------------------------- steps 8-9
def _finish(p: SectionPass, box_ext: np.ndarray, off_fraction: float, name: str) -> WireCenterline:
    """End finishing: drop the sections within END_TRIM_MM of the ends, rebuild the ends from
    the tangents, a cubic spline through the centers sampled uniformly, frames and angles."""
    arc_s = arc_length(p.samples)
    keep = np.flatnonzero(p.valid)
    first_ok = np.searchsorted(arc_s, arc_of(p.samples, p.ends[0]) + END_TRIM_MM)
    last_ok = np.searchsorted(arc_s, arc_of(p.samples, p.ends[1]) - END_TRIM_MM)
    keep = keep[(keep >= first_ok) & (keep <= last_ok)]
    short = ScanError(
        f"{name}: no cross-section lies {END_TRIM_MM:g} mm clear of the part's ends; "
        "the part is too short for a wire"
    )
    if len(keep) == 0:
        raise short
    full, measured, lo, hi = rebuild_ends(p.centers[keep], p.ends, p.spacing_mm)
    if hi <= lo:
        raise short
    keep = keep[lo:hi]
    out_pts, arc_f, arc_u = _spline(full, p.spacing_mm)
    t, k = derivatives(out_pts, arc_u[1] - arc_u[0])
    e1, e2 = transport_frame(t)
    # measured = within half a spacing of a kept section; the width axis between its stations
    dist, j = cKDTree(p.centers[keep]).query(out_pts, k=1)
    arc_m = arc_f[measured]
    inside = (arc_u >= arc_m[0] - 1e-9) & (arc_u <= arc_m[-1] + 1e-9)
    out_valid = (dist < 0.6 * p.spacing_mm) & inside
    aw = _axes_along(p.a_w[keep], arc_f[measured], arc_u, j, p.spacing_mm)
    aw = aw - np.sum(aw * t, 1, keepdims=True) * t
    aw /= np.linalg.norm(aw, axis=1, keepdims=True)
    th = np.arctan2(np.sum(aw * e2, 1), np.sum(aw * e1, 1))
    hw, hh, r = p.reference
    return WireCenterline(
        points_mm=out_pts,
        arc_mm=arc_u,
        tangents=t,
        a_w=aw,
        a_h=np.cross(t, aw),
        e1=e1,
        e2=e2,
        theta_rad=continuous_angles(th, out_valid, float(arc_u[1] - arc_u[0]), hw / hh),
        curvature=k,
        valid=out_valid,
        rms_mm=np.where(out_valid, p.fit.rms[keep][j], np.nan),
        width_mm=2 * hw,
        height_mm=2 * hh,
        edge_radius_mm=r,
        section_rms_mm=p.section_rms_mm,
        box_extents_mm=box_ext,
        off_fraction=off_fraction,
        from_nominal=p.from_nominal,
        stations=_stations(p, out_pts, arc_u),
    )


#: two consecutive stations at most this many spacings apart, their width axes within
#: AXES_AGREE_DEG of each other (mod 180 deg), give the samples between them their axis
#: interpolated (else the nearest station's: across a gap, or a quarter ambiguity)
AXES_STEP, AXES_AGREE_DEG = 1.5, 20.0


def _axes_along(
    a_w: np.ndarray, arc_st: np.ndarray, arc_u: np.ndarray, nearest: np.ndarray, spacing_mm: float
) -> np.ndarray:
    """The width axes (n, 3) at the centerline's samples (arc arc_u (n,) mm) from the kept
    stations' axes a_w (k, 3) at arc arc_st (k,) mm (increasing): linear in arc between two
    consecutive stations (see AXES_STEP), else the nearest station's (nearest (n,) int). The
    nearest station's axis alone puts a torsion's angle up to half a spacing's twist off (0.94
    deg at 7.5 deg/mm and 0.25 mm), its sign flipping where the samples' phase against the
    stations slips: the 3.00 x 2.80 torsion part (independent scan generators, seeds 3, 6, 9,
    11) read its angle 0.9 deg ahead over the ramp's first half and behind over its second,
    its T 0.31 to 0.45 mm long."""
    out = a_w[nearest]
    k = np.searchsorted(arc_st, arc_u)
    inner = (k > 0) & (k < len(arc_st))
    k0, k1 = np.clip(k - 1, 0, len(arc_st) - 1), np.clip(k, 0, len(arc_st) - 1)
    span = arc_st[k1] - arc_st[k0]
    dot = np.sum(a_w[k0] * a_w[k1], 1)
    ok = (
        inner
        & (span <= AXES_STEP * spacing_mm)
        & (np.abs(dot) >= np.cos(np.radians(AXES_AGREE_DEG)))
    )
    w = ((arc_u - arc_st[k0]) / np.maximum(span, 1e-12))[:, None]
    mixed = (1.0 - w) * a_w[k0] + w * np.sign(dot + 1e-12)[:, None] * a_w[k1]
    return np.where(ok[:, None], mixed, out)


def _stations(p: SectionPass, out_pts: np.ndarray, arc_u: np.ndarray) -> Stations:
    """The final pass's stations placed on the finished centerline (out_pts (n, 3) mm at arc
    arc_u (n,) mm): each at the arc of the nearest centerline point to its center."""
    j = cKDTree(out_pts).query(p.centers, k=1)[1]
    sides = p.coverage.sides
    return Stations(
        arc_mm=arc_u[j],
        valid=p.valid.copy(),
        coverage=p.coverage.fraction.copy(),
        sides_seen=np.stack(
            [sides[:, 0].astype(int) + sides[:, 2], sides[:, 1].astype(int) + sides[:, 3]], 1
        ),
        half_sizes_mm=p.fit.shape[:, :2].copy(),
        flank_sums=p.flank_sums,
        profile=p.profile,
        profile_axes=p.profile_axes,
        centers_mm=p.centers,
        fitted=p.fitted.copy(),
    )


def _spline(full: np.ndarray, spacing_mm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 8: a cubic interpolating spline through the points full (k, 3) mm by arc length
    (a long gap in a straight bridged first: :func:`geometry.course.bridge_straight_gaps`),
    sampled about spacing_mm apart. Returns (points (n, 3) mm, arc of full (k,) mm, arc of the
    samples (n,) mm)."""
    from scipy.interpolate import make_interp_spline

    # a long gap in a straight is bridged by a cubic tangent to its sides, not by the spline
    dense, at = bridge_straight_gaps(full, spacing_mm)
    arc_d = arc_length(dense)
    ok = np.r_[True, np.diff(arc_d) > 1e-6]
    spl = make_interp_spline(arc_d[ok], dense[ok], k=3)
    n_out = max(int(round(arc_d[-1] / spacing_mm)), 4)
    arc_u = np.linspace(0.0, arc_d[-1], n_out + 1)
    return spl(arc_u), arc_d[at], arc_u


def centerline_from_points(
    points: np.ndarray,
    name: str = "scan",
    nominal: Section | None = None,
    graph: VoxelGraph | None = None,
) -> WireCenterline:
    """Steps 2 to 9 for cleaned surface samples (m, 3) mm (nominal: the wire's section as
    scanned, (hw, hh, r) mm, or None; graph: their voxel graph when built already,
    :func:`geometry.io.largest_component`); the stages' wall seconds (graph guess, passes,
    spline and ends) are in ``stage_seconds``."""
    stages: dict[str, float] = {}
    with timed(stages, "graph_guess"):
        guess = initial_guess(points, name=name, graph=graph)
    cl = refine(points, guess, name=name, nominal=nominal)
    cl.stage_seconds = {**stages, **cl.stage_seconds}
    return cl
