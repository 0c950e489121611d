"""A bend width the scan did not measure (geometry.bent_section: None, named in the bend's
``unmeasured`` list) goes through the application as "not measured": null in the journal's
features, no point in the recording's series, the other bends' and widths' values kept."""

from __future__ import annotations

import json

import numpy as np

from geometry.elements import Element
from hairpin_watch.matching import Match
from hairpin_watch.review_series import log_scan_series

_REASON = "bend 1: inner width not measured: its one face seen ... 50 % needed"


def _bend(inner: float | None) -> dict:
    return {
        "kind": "B",
        "angle_deg": 60.0,
        "radius_mm": 4.0,
        "axis": "w",
        "rotation_deg": 0.0,
        "inner_width_mm": inner,
        "outer_width_mm": 2.15,
        "section_height_mm": 4.6,
        "keystone_ratio": None if inner is None else inner / 2.15,
        "section_coverage": 0.5,
        **(
            {"unmeasured": [{"quantity": "inner_width_mm", "reason": _REASON}]}
            if inner is None
            else {}
        ),
    }


def _match() -> Match:
    elements: list[Element] = [
        {"kind": "S", "length_mm": 40.0},
        _bend(None),  # type: ignore[list-item]
        {"kind": "S", "length_mm": 20.0},
        _bend(2.9),  # type: ignore[list-item]
        {"kind": "S", "length_mm": 40.0},
    ]
    angles = np.array([60.0, 60.0])
    return Match(
        "forward", elements, angles, angles, 0 * angles, angles * 0 + 4.0, 0 * angles, angles
    )


def test_the_journal_keeps_an_unmeasured_width_as_null():
    section = json.loads(json.dumps(_match().features()))["section"]
    assert section[0]["inner_width_mm"] is None and section[0]["keystone_ratio"] is None
    assert section[0]["outer_width_mm"] == 2.15
    assert section[1]["inner_width_mm"] == 2.9


class _Stream:
    """What log_scan_series logs: the entity paths."""

    def __init__(self) -> None:
        self.paths: list[str] = []

    def log(self, path: str, *_: object) -> None:
        self.paths.append(path)


def test_the_recording_logs_no_point_for_an_unmeasured_width():
    rec = _Stream()
    bends = [b for b in _match().elements if b["kind"] == "B"]
    log_scan_series(
        rec,
        run=1,
        bend_error_deg=[0.01, -0.02],
        tolerance_deg=np.array([0.1, 0.1]),
        bends=bends,
        in_tolerance=True,
    )
    assert "/section/BOP1/outer_width_mm" in rec.paths
    assert "/section/BOP1/inner_width_mm" not in rec.paths
    assert "/section/BOP1/keystone_ratio" not in rec.paths
    assert {"/section/BOP2/inner_width_mm", "/section/BOP2/keystone_ratio"} <= set(rec.paths)
