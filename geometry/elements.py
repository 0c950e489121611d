"""The element contract: the one data shape that geometry, models, plant_fmu and hairpin_watch share.

A hairpin is an ordered list of design elements in the paper's classification (its Fig. 3):

- straight ``S``: ``length_mm``;
- bend ``B``: ``angle_deg`` (after springback, as the part is), ``radius_mm`` (inner radius: the die
  radius for a design, the inner surface for a scan), ``axis`` (``"h"``: bent in height direction,
  the height lies in the bending plane; ``"w"``: in width direction), ``rotation_deg`` (signed
  rotation of this bend's plane from the previous bend's, about the straight between them; 0 for
  the first bend);
- torsion ``T``: ``twist_deg`` over ``length_mm``.

A measured part's section axes follow the same convention: the width axis ``a_w`` and the height
axis ``a_h = t x a_w`` (``t`` the tangent along the element order); the first bend curves toward
``+a_h`` (axis ``h``) or ``+a_w`` (axis ``w``), and later rotations are signed about ``t``.

The geometry model adds measured extras to a bend (``centerline_radius_mm``, ``arc_length_mm``,
``radius_se_mm``, ``bend_angle_integral_deg``, ``radius_from`` with ``face_radius_mm`` and
``face_radius_se_mm``, see :mod:`geometry.face_radius`, and its section as bent: ``inner_width_mm``,
``outer_width_mm``, ``section_height_mm``, ``keystone_ratio``, ``inner_width_ratio``,
``outer_width_ratio``, ``section_height_ratio``, ``section_coverage``, see
:mod:`geometry.bent_section`), and to a torsion and a straight that ends at one ``length_se_mm``
(:func:`geometry.torsion_ramp.torsion_ramp`); they are optional (``NotRequired``), and a design file carries
only the required keys (:data:`DESIGN_KEYS`). A measured quantity the scan does not measure (the
coverage contract, :func:`geometry.analyze._covered`) is None, never a made-up number, and
named in the element's ``unmeasured`` list with its reason (``{"quantity": key, "reason": ...}``):
a bend seen too little for its radius and section, and the straights that end at its tangent
points; a bend's width whose side the scan does not show; a torsion's or a straight's length at a
torsion's end that a gap hid (its standard error over 0.15 mm). A design's values are always numbers.

Elements are plain dicts typed as :class:`typing.TypedDict`, so they are JSON as they stand: files
and the CLI read and write them with :mod:`json` at the edges, everything in between passes these
types. The helpers beside them (reversal, angle wrapping, the line fit) are pure functions.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Literal, NotRequired, TypedDict, TypeVar, cast, overload

import numpy as np

Axis = Literal["h", "w"]


class Unmeasured(TypedDict):
    """A quantity of a measured element the scan does not measure (its key is None), and why."""

    quantity: str
    reason: str


class Straight(TypedDict):
    kind: Literal["S"]
    length_mm: float | None  # None: a measured straight whose end the scan did not measure
    # measured extra (the geometry model): the standard error of length_mm where it ends at a
    # torsion (the ramp's end pinned by the section angles the scan saw)
    length_se_mm: NotRequired[float]
    unmeasured: NotRequired[list[Unmeasured]]


class Bend(TypedDict):
    kind: Literal["B"]
    angle_deg: float
    radius_mm: float | None  # None: a measured bend whose radius the scan did not measure
    axis: Axis
    rotation_deg: float
    # measured extras (the geometry model); absent in a design file
    angle_se_deg: NotRequired[float | None]  # None: its straights too short to say
    centerline_radius_mm: NotRequired[float | None]
    arc_length_mm: NotRequired[float | None]
    radius_se_mm: NotRequired[float | None]
    bend_angle_integral_deg: NotRequired[float]
    # where radius_mm comes from ("centerline" or "centerline+face") and the faces' own reading
    radius_from: NotRequired[Literal["centerline", "centerline+face"]]
    face_radius_mm: NotRequired[float]
    face_radius_se_mm: NotRequired[float]
    # the section as bent (geometry.bent_section): across the bending plane at the inner and
    # outer end of the straight faces, in the plane, their ratios to the straights', seen share
    inner_width_mm: NotRequired[float | None]
    outer_width_mm: NotRequired[float | None]
    section_height_mm: NotRequired[float | None]
    keystone_ratio: NotRequired[float | None]
    inner_width_ratio: NotRequired[float | None]
    outer_width_ratio: NotRequired[float | None]
    section_height_ratio: NotRequired[float | None]
    section_coverage: NotRequired[float]
    # what the scan did not measure (those keys None), with the reason and figure
    unmeasured: NotRequired[list[Unmeasured]]


class Torsion(TypedDict):
    kind: Literal["T"]
    twist_deg: float
    length_mm: float | None  # None: a measured torsion whose ends the scan did not pin
    # measured extra (the geometry model): the standard error of length_mm
    length_se_mm: NotRequired[float]
    unmeasured: NotRequired[list[Unmeasured]]


Element = Straight | Bend | Torsion

#: The keys a design file carries per element kind (the measured extras are dropped).
DESIGN_KEYS: dict[str, tuple[str, ...]] = {
    "S": ("kind", "length_mm"),
    "B": ("kind", "angle_deg", "radius_mm", "axis", "rotation_deg"),
    "T": ("kind", "twist_deg", "length_mm"),
}

E = TypeVar("E", bound=Mapping[str, Any])


def bends(elements: Sequence[Element]) -> list[Bend]:
    """The bends of a part, in order along the wire."""
    return [e for e in elements if e["kind"] == "B"]


def design_element(element: Element) -> Element:
    """The element with only the keys a design file carries (see :data:`DESIGN_KEYS`)."""
    keys = DESIGN_KEYS[element["kind"]]
    return cast(Element, {k: element[k] for k in keys if k in element})  # type: ignore[literal-required]


def reverse_elements(elements: Sequence[E]) -> list[E]:
    """The same part described from its other end: the order reversed, each bend's
    ``rotation_deg`` taken from the bend that followed it (a rotation belongs to the straight
    between two bends and keeps its sign under reversal), the new first bend's rotation 0;
    twists unchanged (a helix keeps its hand). Copies; the input is not changed."""
    out = [dict(e) for e in elements]
    bend_ids = [i for i, e in enumerate(out) if e.get("kind") == "B"]
    rotations = [float(out[i].get("rotation_deg", 0.0)) for i in bend_ids]
    for k, i in enumerate(bend_ids):
        out[i]["rotation_deg"] = rotations[k + 1] if k + 1 < len(bend_ids) else 0.0
    return cast(list[E], out[::-1])


@overload
def wrap_deg(angle_deg: float) -> float: ...
@overload
def wrap_deg(angle_deg: np.ndarray) -> np.ndarray: ...
def wrap_deg(angle_deg: float | np.ndarray) -> float | np.ndarray:
    """An angle (or array of angles), deg, wrapped into [-180, 180)."""
    if isinstance(angle_deg, np.ndarray):
        return (angle_deg + 180.0) % 360.0 - 180.0
    return float((float(angle_deg) + 180.0) % 360.0 - 180.0)


def fit_line(points_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares line through points (m, 3) float, mm: its centroid (3,) mm and unit
    direction (3,), oriented from the first point toward the last."""
    p = np.asarray(points_mm, dtype=float)
    centroid = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - centroid, full_matrices=False)
    direction = vt[0]
    if np.dot(p[-1] - p[0], direction) < 0:
        direction = -direction
    return centroid, direction


def line_weights(
    points_mm: np.ndarray, center: np.ndarray, direction: np.ndarray, clip_mm: float = 0.02
) -> np.ndarray:
    """Tukey weights (m,) in [0, 1] of points (m, 3) mm by their distance to the line (center
    (3,) mm, unit direction (3,)), scaled by clip_mm or three times the median distance."""
    rel = points_mm - center
    dist = np.linalg.norm(rel - np.outer(rel @ direction, direction), axis=1)
    scale = max(clip_mm, 3.0 * float(np.median(dist)))
    return np.clip(1.0 - (dist / scale) ** 2, 0.0, None) ** 2


def fit_line_robust(
    points_mm: np.ndarray,
    clip_mm: float = 0.02,
    iterations: int = 4,
    start: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`fit_line` with Tukey weights (clip_mm) on the points' distances to the line: a run
    of points off the wire's axis (a stripped leg end seen from one side, a bad cut) leaves it.
    points (m, 3) float, mm; start: points (k, 3) whose plain fit starts it (default: all)
    -> (centroid (3,) mm, unit direction (3,) from the first point toward the last)."""
    p = np.asarray(points_mm, dtype=float)
    c, d = fit_line(p if start is None else start)
    if np.dot(p[-1] - p[0], d) < 0:
        d = -d
    for _ in range(iterations):
        w = line_weights(p, c, d, clip_mm)
        if w.sum() < 3:
            break
        c = (w[:, None] * p).sum(axis=0) / w.sum()
        rel = (p - c) * np.sqrt(w)[:, None]
        d_new = np.linalg.svd(rel, full_matrices=False)[2][0]
        d = d_new if np.dot(d_new, d) > 0 else -d_new
    return c, d
