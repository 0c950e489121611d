"""Ground truth of a synthetic hairpin and the comparison of an analysis with it.

The truth is the design itself (:func:`true_features`: what a perfect analysis reports, built by
:mod:`geometry.sweep`, not by the analysis) and its ideal centerline (:func:`centerline_rms_mm`).
:func:`compare` scores an :class:`geometry.analyze.Analysis` against it in the better of the two
directions; :mod:`geometry.accuracy` holds the cases and bounds the tests and benchmark use.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, cast

import numpy as np

from geometry.elements import Bend, Element, Straight, Torsion, reverse_elements, wrap_deg
from geometry.frames import rotation_matrices, signed_angle_deg
from geometry.sweep import DEFAULT_CHORD_TOL_MM, centerline
from geometry.wire import scanned_wire, wire_sizes


def true_features(
    elements: Sequence[Element], wire_mm: Mapping[str, Any], step_mm: float = 0.1
) -> dict[str, Any]:
    """What ``analyze`` should report for a perfect scan of the design (in design coordinates).

    Returns {"wire": wire_mm (floats), "elements": [...], "centerline_mm": (n, 3) float,
    "length_mm": total centerline length, "centerline": the :class:`geometry.sweep.Centerline`}.
    Elements: S {"kind", "length_mm"}; B {"kind", "angle_deg", "radius_mm",
    "centerline_radius_mm", "axis", "rotation_deg"} with rotation_deg measured from the built
    centerline (signed angle about t from the previous bend's end curvature direction, in
    (-180, 180], 0 for the first); T {"kind", "twist_deg", "length_mm"}.
    """
    w, h, r = wire_sizes(wire_mm)
    cl = centerline(elements, wire_mm, step_mm, DEFAULT_CHORD_TOL_MM)
    out: list[Element] = []
    bend_at = {b["element_index"]: b for b in cl.bends}
    d_end = None
    for i, e in enumerate(elements):
        if e["kind"] == "S":
            out.append({"kind": "S", "length_mm": float(cast(float, e["length_mm"]))})
        elif e["kind"] == "T":
            out.append(
                {
                    "kind": "T",
                    "twist_deg": float(e["twist_deg"]),
                    "length_mm": float(cast(float, e["length_mm"])),
                }
            )
        else:
            b = bend_at[i]
            # (signed_angle_deg is in (-180, 180] already)
            rot = (
                0.0
                if d_end is None
                else float(
                    signed_angle_deg(
                        d_end, b["d"], cl.frames[np.flatnonzero(cl.element_index == i)[0] - 1, 0]
                    )
                )
            )
            out.append(
                {
                    "kind": "B",
                    "angle_deg": float(e["angle_deg"]),
                    "radius_mm": float(cast(float, e["radius_mm"])),
                    "centerline_radius_mm": b["rho_mm"],
                    "axis": e.get("axis", "h"),
                    "rotation_deg": rot,
                }
            )
            d_end = rotation_matrices(b["b"], np.array([math.radians(b["angle_deg"])]))[0] @ b["d"]
    return {
        "wire": {"width_mm": w, "height_mm": h, "edge_radius_mm": r},
        "elements": out,
        "centerline_mm": cl.points_mm,
        "length_mm": cl.length_mm,
        "centerline": cl,
    }


def polyline_distance_mm(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Distance (mm) of each point (m, 3) to a polyline (n, 3) -> (m,) float.

    Exact point-to-segment distance over the segments beside the nearest polyline vertex (the
    polyline must be sampled finer than its curvature radius, as
    :func:`geometry.sweep.centerline` is).
    """
    from scipy.spatial import cKDTree

    pts = np.asarray(points, float).reshape(-1, 3)
    line = np.asarray(polyline, float).reshape(-1, 3)
    _, k = cKDTree(line).query(pts)
    best = np.linalg.norm(pts - line[k], axis=1)
    for lo in (k - 1, k):  # the segment before and after the vertex
        lo = np.clip(lo, 0, len(line) - 2)
        a, b = line[lo], line[lo + 1]
        ab = b - a
        u = np.clip(np.einsum("ij,ij->i", pts - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
        best = np.minimum(best, np.linalg.norm(pts - (a + u[:, None] * ab), axis=1))
    return best


def centerline_rms_mm(
    points_mm: np.ndarray,
    elements: Sequence[Element],
    wire_mm: Mapping[str, Any],
    pose: np.ndarray | None = None,
) -> float:
    """RMS distance (mm) of a measured centerline (m, 3), in scan coordinates, to the ideal one
    of the design moved by ``pose`` (4, 4) (the :class:`geometry.scanner.ScanResult` pose;
    None = identity)."""
    line = centerline(elements, wire_mm, step_mm=0.05).points_mm
    if pose is not None:
        pose = np.asarray(pose, float)
        line = line @ pose[:3, :3].T + pose[:3, 3]
    return float(np.sqrt(np.mean(polyline_distance_mm(points_mm, line) ** 2)))


#: a shallower bend's radius is not scored (any scan pins it poorly: see features.fillet_fit)
RADIUS_MIN_ANGLE_DEG = 20.0


def element_errors(measured: Sequence[Element], truth: Sequence[Element]) -> dict[str, Any]:
    """Worst absolute errors of measured vs true elements in the same order.

    Returns {"count_ok", "kinds_ok", "axes_ok", "angle_deg", "radius_mm" (bends of
    RADIUS_MIN_ANGLE_DEG and more), "length_mm", "twist_deg", "rotation_deg"} (max abs errors;
    nan where there is nothing to compare).
    """
    out: dict[str, Any] = {"count_ok": len(measured) == len(truth)}
    out["kinds_ok"] = out["count_ok"] and all(
        m["kind"] == t["kind"] for m, t in zip(measured, truth)
    )
    errs: dict[str, list[float]] = {
        k: [] for k in ("angle_deg", "radius_mm", "length_mm", "twist_deg", "rotation_deg")
    }
    axes_ok = out["kinds_ok"]
    if out["kinds_ok"]:
        for m, t in zip(measured, truth):
            if t["kind"] == "B":
                mb = cast(Bend, m)
                errs["angle_deg"].append(abs(mb["angle_deg"] - t["angle_deg"]))
                if t["angle_deg"] >= RADIUS_MIN_ANGLE_DEG:
                    errs["radius_mm"].append(_abs_error(mb["radius_mm"], t["radius_mm"]))
                errs["rotation_deg"].append(abs(wrap_deg(mb["rotation_deg"] - t["rotation_deg"])))
                axes_ok &= mb["axis"] == t["axis"]
            else:
                errs["length_mm"].append(_abs_error(cast(Straight, m)["length_mm"], t["length_mm"]))
                if t["kind"] == "T":
                    errs["twist_deg"].append(abs(cast(Torsion, m)["twist_deg"] - t["twist_deg"]))
    out["axes_ok"] = bool(axes_ok)
    for k, v in errs.items():
        out[k] = float(np.nanmax(v)) if np.isfinite(v).any() else float("nan")
    return out


def _abs_error(measured: float | None, true: float | None) -> float:
    """|measured - true|; nan for a quantity the scan did not measure (None: not scored)."""
    if measured is None or true is None:
        return float("nan")
    return abs(measured - true)


def width_errors(
    measured: Sequence[Mapping[str, Any]], truth: Sequence[Mapping[str, float]]
) -> dict[str, float]:
    """Worst errors of the measured bends' sections (measured: the analysis' bends, in the
    truth's order) against :func:`geometry.deformed_wire.bend_section_truth`: "width_mm" (inner
    and outer width), "keystone_err" (ratio), nan where no bend reports them; and
    "widths_unmeasured", how many inner and outer widths the scan did not measure (None)."""
    widths, keystones, unmeasured = [], [], 0
    for m, t in zip(measured, truth):
        for key in ("inner_width_mm", "outer_width_mm"):
            if m.get(key) is not None:
                widths.append(abs(m[key] - t[key]))
            else:  # (absent: a bend without a station in its arc)
                unmeasured += 1
        if m.get("keystone_ratio") is not None:
            keystones.append(abs(m["keystone_ratio"] - t["keystone_ratio"]))
    return {
        "width_mm": max(widths) if widths else float("nan"),
        "keystone_err": max(keystones) if keystones else float("nan"),
        "widths_unmeasured": float(unmeasured),
    }


def compare(
    analysis: Any,
    elements: Sequence[Element],
    wire: Mapping[str, Any],
    pose: np.ndarray | None,
    sections: Sequence[Mapping[str, float]] | None = None,
) -> dict[str, Any]:
    """Errors of an Analysis against the design it was scanned from, in the better direction.

    wire: the conductor (coating added by :func:`geometry.wire.scanned_wire`); sections: the
    bends' true sections (:func:`geometry.deformed_wire.bend_section_truth`; None: not scored).
    Returns :func:`element_errors` plus "direction", "centerline_rms_mm", "wire_err_mm" (max abs
    error of width, height; the edge radius is reported apart as "edge_radius_err_mm") and
    :func:`width_errors`.
    """
    wire_mm = scanned_wire(wire)
    fwd = true_features(elements, wire_mm)["elements"]
    rev = true_features(reverse_elements(elements), wire_mm)["elements"]
    ef, er = element_errors(analysis.elements, fwd), element_errors(analysis.elements, rev)

    def score(e: dict[str, Any]) -> float:
        if not e["kinds_ok"]:
            return float("inf")
        if not e["axes_ok"]:
            return 1e6
        return float(np.nansum([e["angle_deg"], e["length_mm"], e["radius_mm"]]))

    out = ef if score(ef) <= score(er) else er
    out["direction"] = "forward" if out is ef else "reverse"
    out["centerline_rms_mm"] = centerline_rms_mm(analysis.centerline_mm, elements, wire_mm, pose)
    out["wire_err_mm"] = max(
        abs(analysis.wire["width_mm"] - wire_mm["width_mm"]),
        abs(analysis.wire["height_mm"] - wire_mm["height_mm"]),
    )
    out["edge_radius_err_mm"] = abs(analysis.wire["edge_radius_mm"] - wire_mm["edge_radius_mm"])
    if sections is not None:
        order = list(sections) if out["direction"] == "forward" else list(sections)[::-1]
        out.update(width_errors(analysis.bends, order))
    return out
