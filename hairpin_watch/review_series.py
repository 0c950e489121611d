"""The recording's series and tables: what one scan, one program and one SPC update log.

Functions of a Rerun stream whose times the caller has set (:class:`hairpin_watch.recording.
Recorder`); paths and styles in :mod:`hairpin_watch.review_layout`. Bends are BOP 1..n.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from hairpin_watch.review_layout import (
    BATCH_KEYS,
    axis_limit_deg,
    bop,
    bop_text,
    tolerance_colour,
)
from hairpin_watch.spc import Chart, RunPoint

#: per-bend section quantities the geometry model may report on a measured bend (logged if so)
SECTION_KEYS = (
    "inner_width_mm",
    "outer_width_mm",
    "section_height_mm",
    "keystone_ratio",
)


def log_scan_series(
    rec: Any,
    *,
    run: int,
    bend_error_deg: Sequence[float],
    tolerance_deg: np.ndarray,
    bends: Sequence[Mapping[str, Any]],
    in_tolerance: bool,
) -> None:
    """One part's points: per bend its error (coloured by tolerance) with the band and the zero
    line, the measured radius and section values present, the run, the verdict as 1 / 0."""
    import rerun as rr

    rec.log("/runs/run", rr.Scalars(float(run)))
    rec.log("/parts/in_tolerance", rr.Scalars(1.0 if in_tolerance else 0.0))
    for k, error in enumerate(bend_error_deg):
        base = f"/deviation/{bop(k)}"
        tol = float(tolerance_deg[k])
        rec.log(
            f"{base}/part",
            rr.Scalars(float(error)),
            rr.SeriesPoints.from_fields(colors=[tolerance_colour(error, tol)]),
        )
        rec.log(f"{base}/tol_upper", rr.Scalars(tol))
        rec.log(f"{base}/tol_lower", rr.Scalars(-tol))
        rec.log(f"{base}/zero", rr.Scalars(0.0))
        limit = axis_limit_deg(tol)
        if abs(error) > limit:  # drawn at the edge of the view's fixed range
            key = "off_scale_high" if error > 0 else "off_scale_low"
            rec.log(f"{base}/{key}", rr.Scalars(float(np.sign(error) * limit)))
        if k < len(bends):
            bend = bends[k]
            if bend.get("centerline_radius_mm") is not None:
                rec.log(f"/radius/{bop(k)}", rr.Scalars(float(bend["centerline_radius_mm"])))
            for key in SECTION_KEYS:
                if bend.get(key) is not None:
                    rec.log(f"/section/{bop(k)}/{key}", rr.Scalars(float(bend[key])))


def log_left_out(
    rec: Any, bend_error_deg: Sequence[float], bops: Sequence[int] | None = None
) -> None:
    """A part with bends left out of their run's means: a cross on those bends' deviation views
    (at its scan); ``bops`` the BOPs (1-based) left out (None: every bend, a program of before)."""
    import rerun as rr

    for k, error in enumerate(bend_error_deg):
        if bops is None or k + 1 in bops:
            rec.log(f"/deviation/{bop(k)}/left_out", rr.Scalars(float(error)))


def program_table(document: Mapping[str, Any]) -> str:
    """The program as a markdown table: per bend the design angle, the target, the die angle sent
    and its change, the run mean it was made from and its standard error."""
    rows = [
        f"## Run {document['run']}: {document['part']} @ {document['cell']}",
        "",
        f"created {document.get('created', '?')}; controller "
        f"{(document.get('controller') or {}).get('law', '?')}",
        "",
        "| bend | design, deg | target, deg | die angle sent, deg | from run mean, deg | stderr |",
        "|---|---:|---:|---:|---:|---:|",
    ]

    def num(v: Any, fmt: str = "{:.3f}") -> str:
        return "–" if v is None else fmt.format(v)

    for k, (op, c) in enumerate(zip(document["operations"], document["control"])):
        rows.append(
            f"| {bop_text(k)} | {num(c.get('reference_deg'), '{:.2f}')} | "
            f"{num(c.get('target_deg'))} | **{num(op.get('bend_deg'))}** | "
            f"{num(c.get('deviation_deg'), '{:+.3f}')} | {num(c.get('stderr_deg'))} |"
        )
    left_out = [s for s in document.get("scans", []) if s.get("left_out")]
    if left_out:
        rows += [
            "",
            "Left out of the mean: "
            + "; ".join(f"{s['name']} ({s.get('reason', '?')})" for s in left_out),
        ]
    for alarm in document.get("alarms", []):
        rows += ["", f"**Alarm:** {alarm}"]
    batch = document.get("batch")
    if batch:
        rows += [
            "",
            f"Batch estimate: E {batch.get('youngs_modulus_gpa', float('nan')):.1f} GPa, "
            f"K {batch.get('swift_k_mpa', float('nan')):.0f} MPa, machine offset "
            f"{batch.get('machine_offset_deg', float('nan')):+.3f} deg"
            + ("" if batch.get("used") else " (shown only)"),
        ]
    return "\n".join(rows) + "\n"


def log_program(rec: Any, document: Mapping[str, Any]) -> None:
    """A program: the die angles sent per bend, the batch estimates, the machine model's
    prediction for the bends it planned (``/machine_model/BOP<k>/{offset_deg,sd_deg}``), the
    table."""
    import rerun as rr

    for k, op in enumerate(document["operations"]):
        if op.get("bend_deg") is not None:
            rec.log(f"/bending/{bop(k)}", rr.Scalars(float(op["bend_deg"])))
    used = document.get("machine_model") or {"bends": [], "offset_deg": [], "sd_deg": []}
    for k, z, sd in zip(used["bends"], used["offset_deg"], used["sd_deg"]):
        rec.log(f"/machine_model/{bop(k)}/offset_deg", rr.Scalars(float(z)))
        rec.log(f"/machine_model/{bop(k)}/sd_deg", rr.Scalars(float(sd)))
    for key, value in (document.get("batch") or {}).items():
        if key in BATCH_KEYS and value is not None:
            rec.log(f"/batch/{key}", rr.Scalars(float(value)))
    rec.log("/program", rr.TextDocument(program_table(document), media_type=rr.MediaType.MARKDOWN))


def log_spc_point(rec: Any, point: RunPoint) -> None:
    """One run's X-bar and s per bend, its limits when the segment has them, Cpk to date, and
    the run mean on the deviation view."""
    import rerun as rr

    for k in range(len(point.xbar_deg)):
        if not np.isfinite(point.xbar_deg[k]):
            continue  # every part's bend left out of this run's mean: no point
        xbar, s = f"/spc/xbar/{bop(k)}", f"/spc/s/{bop(k)}"
        rec.log(f"{xbar}/xbar", rr.Scalars(float(point.xbar_deg[k])))
        rec.log(f"{s}/s", rr.Scalars(float(point.s_deg[k])))
        rec.log(f"/deviation/{bop(k)}/run_mean", rr.Scalars(float(point.xbar_deg[k])))
        limits = (
            (f"{xbar}/center", point.center_deg),
            (f"{xbar}/ucl", point.ucl_deg),
            (f"{xbar}/lcl", point.lcl_deg),
            (f"{s}/center", point.s_center_deg),
            (f"{s}/ucl", point.s_ucl_deg),
            (f"{s}/lcl", point.s_lcl_deg),
        )
        for path, values in limits:
            if values is not None and np.isfinite(values[k]):
                rec.log(path, rr.Scalars(float(values[k])))
        if point.cpk is not None and np.isfinite(point.cpk[k]):
            rec.log(f"/spc/cpk/{bop(k)}", rr.Scalars(float(point.cpk[k])))


def spc_points_to_log(chart: Chart, logged: dict[int, bool]) -> list[RunPoint]:
    """The runs not logged yet, or logged before their segment had limits (each run is logged
    at most twice); ``logged`` (run -> had limits) is updated."""
    out = []
    for p in chart.runs:
        has = p.ucl_deg is not None
        if p.run not in logged or (has and not logged[p.run]):
            out.append(p)
            logged[p.run] = has
    return out
