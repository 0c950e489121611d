"""Config, journal, control law, matching, program files: the daemon's pure and file parts."""

from __future__ import annotations

import json
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from hwkit import PAPER, SPATIAL, design_dict

from hairpin_watch import config, matching, program
from hairpin_watch.control import Settings
from hairpin_watch.design import load_design
from hairpin_watch.errors import UserError
from hairpin_watch.journal import Journal


# --------------------------------------------------------------------------------- config
def test_config_roundtrip_and_errors(tmp_path):
    path = config.write_config(
        tmp_path,
        {
            "cell": {"name": "c7", "parts_per_run": 6},
            "control": {"gain": 0.5, "dead_band_deg": 0.05},
            "watch": {"observer": "polling"},
        },
    )
    cfg = config.load_config(tmp_path)
    assert (cfg.name, cfg.parts_per_run) == ("c7", 6)
    assert cfg.control == {
        "law": "kalman",
        "gain": 0.5,
        "level_gain": 0.5,
        "drift_gain": 0.1,
        "dead_band_deg": 0.05,
        "change_threshold": 4.0,
        "warmup_runs": 2.0,
        "drift_sd_deg": 0.05,
        "warmup_sd_deg": 0.02,
        "level_noise_deg": 0.01,
        "drift_noise_deg": 0.002,
        "identify_batch": False,
        "repeatability_deg": 0.02,
        "outlier_sigma": 5.0,
        "outlier_deg": 0.3,
        "max_deviation_deg": 10.0,
        "symmetric_parts": "average",
    }
    assert cfg.settings.law == "kalman" and cfg.settings.gain == 0.5
    assert cfg.settings.warmup_runs == 2.0
    assert (cfg.outliers.floor_deg, cfg.outliers.limit_sigma) == (0.02, 5.0)
    assert cfg.tolerance == {"angle_deg": 0.0, "length_mm": 0.0}
    assert cfg.watch["observer"] == "polling"
    assert cfg.watch["ignore_patterns"] == ["*.tmp", "*.part", ".*", "*~"]
    assert "# Run-to-run control" in path.read_text()
    path.write_text(path.read_text().replace("gain = 0.5", "gian = 0.5"))
    with pytest.raises(UserError, match="unknown key control.gian"):
        config.load_config(tmp_path)
    path.write_text("[control]\ngain = 1.5\n")
    with pytest.raises(UserError, match="gain must be in"):
        config.load_config(tmp_path)
    path.write_text('[control]\nlaw = "pid"\n')
    with pytest.raises(
        UserError, match="control.law must be one of 'eq1', 'ewma', 'dewma', 'kalman'"
    ):
        config.load_config(tmp_path)
    path.write_text("[control]\nidentify_batch = 1\n")
    with pytest.raises(UserError, match="identify_batch must be true or false"):
        config.load_config(tmp_path)
    path.write_text("[tolerance]\nangle_deg = -0.1\n")
    with pytest.raises(UserError, match="tolerance.angle_deg must not be negative"):
        config.load_config(tmp_path)
    path.write_text("[control]\nwarmup_sd_deg = -0.01\n")
    with pytest.raises(UserError, match="control.warmup_sd_deg must not be negative"):
        config.load_config(tmp_path)
    path.write_text("[control]\nrepeatability_deg = 0\n")
    with pytest.raises(UserError, match="repeatability_deg must be positive"):
        config.load_config(tmp_path)
    path.write_text('[watch]\nobserver = "fsevents"\n')
    with pytest.raises(UserError, match="observer"):
        config.load_config(tmp_path)
    with pytest.raises(UserError, match="no cell folder"):
        config.load_config(tmp_path / "nowhere")


# ------------------------------------------------------------------------------- matching
def test_match_either_direction_and_other_parts():
    from geometry.elements import reverse_elements

    d = design_dict(SPATIAL)
    measured = [dict(e) for e in d["elements"]]
    angles = [61.0, 74.0, 45.5, 29.0]
    k = 0
    for e in measured:
        if e["kind"] == "B":
            e["angle_deg"] = angles[k]
            k += 1
    fwd = matching.match_design(measured, d["elements"])
    rev = matching.match_design(reverse_elements(measured), d["elements"])
    for m, direction in ((fwd, "forward"), (rev, "reverse")):
        assert m.direction == direction
        np.testing.assert_allclose(m.measured_deg, angles)
        np.testing.assert_allclose(m.deviation_deg, np.array(angles) - [60, 75, 45, 30])
        np.testing.assert_allclose(m.rotation_deg, [0, 90, -90, 90])
    paper = design_dict(PAPER)
    with pytest.raises(matching.MatchError, match="another part"):
        matching.match_design(measured, paper["elements"])
    swapped = [dict(e) for e in measured]
    swapped[1]["axis"] = "w"
    with pytest.raises(matching.MatchError, match="BOP 1 axis w"):
        matching.match_design(swapped, d["elements"])


# -------------------------------------------------------------------------------- journal
def test_journal_transaction_is_all_or_nothing(tmp_path):
    j = Journal(tmp_path / "j.sqlite")
    with pytest.raises(RuntimeError):
        with j.transaction():
            j.add_scan(name="a.stl", sha256="0" * 64, status="accepted", run=0)
            raise RuntimeError("crash between the scan and its program")
    assert j.scans() == []
    with j.transaction():
        j.add_scan(name="a.stl", sha256="0" * 64, status="accepted", run=0, features={"x": 1})
        j.add_run(1, state={"target_deg": [60.0]}, program={"run": 1}, created_at="t")
    j.close()
    j = Journal(tmp_path / "j.sqlite")
    assert [r["name"] for r in j.scans()] == ["a.stl"] and j.latest_run()["run"] == 1
    assert j.first_by_sha("0" * 64)["status"] == "accepted"
    j.close()


# ------------------------------------------------------------------------------- programs
def _doc(run: int = 1) -> dict:
    design = load_design(PAPER)
    n = len(design.bends)
    return program.build_program(
        cell="c",
        design=design,
        run=run,
        created="2026-12-13T16:00:00.000Z",
        wire=design.wire,
        material=design.material,
        bend_deg=np.full(n, 61.1),
        target_deg=np.full(n, 60.7),
        residual_deg=np.full(n, 1e-4),
        inside=np.ones(n, bool),
        controller=program.controller_block(Settings(), identify_batch=True),
        batch={"youngs_modulus_gpa": 81.5, "swift_k_mpa": 470.0, "machine_offset_deg": 0.8},
        measured_deg=np.full(n, 59.3),
        deviation_deg=np.full(n, -0.7),
        stderr_deg=np.full(n, 0.008),
        scans=[
            {"name": "a.stl", "sha256": "a" * 64, "left_out": False},
            {"name": "b.stl", "sha256": "b" * 64, "left_out": True, "reason": "bend 1 is off"},
        ],
    )


def test_program_document_validates_and_has_the_operations():
    doc = _doc()
    program.validate_program(doc)
    assert [op["feed_mm"] for op in doc["operations"]] == [60.0, 25.0, 25.0]
    assert doc["operations"][0] == {
        "feed_mm": 60.0,
        "rotation_deg": 0.0,
        "axis": "h",
        "die_radius_mm": 4.0,
        "bend_deg": 61.1,
    }
    assert doc["control"][0]["deviation_deg"] == -0.7 and doc["tail_feed_mm"] == 60.0
    assert doc["control"][0]["stderr_deg"] == 0.008 and doc["controller"]["law"] == "kalman"
    assert doc["batch"]["youngs_modulus_gpa"] == 81.5
    import jsonschema

    bad = json.loads(json.dumps(doc))
    bad["operations"][0]["bend_deg"] = "61"
    with pytest.raises(jsonschema.ValidationError):
        program.validate_program(bad)
    no_law = json.loads(json.dumps(doc))
    no_law["controller"]["law"] = "pid"
    with pytest.raises(jsonschema.ValidationError):
        program.validate_program(no_law)


def test_atomic_write_readers_never_see_a_part(tmp_path):
    """A reader polling next.json while it is rewritten sees only complete documents."""
    docs = [program.program_text(_doc(run)) for run in range(1, 4)]
    docs = [d + " " * (20000 * i) for i, d in enumerate(docs)]  # different sizes
    target = tmp_path / "next.json"
    program.atomic_write_text(target, docs[0])
    seen, stop = [], threading.Event()

    def reader():
        while not stop.is_set():
            seen.append(target.read_text())

    t = threading.Thread(target=reader)
    t.start()
    for i in range(150):
        program.atomic_write_text(target, docs[i % 3])
    stop.set()
    t.join()
    assert len(seen) > 10 and set(seen) <= set(docs)
    assert [p.name for p in tmp_path.iterdir()] == ["next.json"]  # no temporary file left
    written = program.write_program(tmp_path, _doc(5))
    assert written.name == "run-000005.json"
    assert json.loads((tmp_path / "next.json").read_text())["run"] == 5
    before = written.stat().st_ino  # same content: not rewritten (restart recovery is a no-op)
    program.write_program(tmp_path, _doc(5))
    assert written.stat().st_ino == before
    program.write_program(tmp_path, _doc(6) | {"run": 5})
    assert written.stat().st_ino != before  # other content: replaced by a rename


# ------------------------------------------------------------------------------ recording
def test_recorder_one_recording_per_day_and_decimation(tmp_path):
    import subprocess
    from datetime import date

    from hairpin_watch.recording import Recorder
    from hairpin_watch.scanview import decimate_mesh

    days = iter([date(2026, 12, 13)] * 2 + [date(2026, 12, 14)] * 2)
    rec = Recorder(tmp_path, "c9", today=lambda: next(days))
    rec.event("first", run=0)
    rec.event("second", run=0)
    rec.event("after midnight", run=1)
    rec.event("more", run=1)
    rec.close()
    rrds = sorted(tmp_path.glob("*.rrd"))
    assert [p.name for p in rrds] == ["c9-2026-12-13.rrd", "c9-2026-12-14.rrd"]
    for path, day in zip(rrds, ("2026-12-13", "2026-12-14")):
        bin_ = Path(sys.executable).parent / "rerun"
        assert subprocess.run([bin_, "rrd", "verify", path], capture_output=True).returncode == 0
        printed = subprocess.run(
            [bin_, "rrd", "print", path], capture_output=True, text=True
        ).stdout
        assert f'"c9-{day}"' in printed and "Blueprint" in printed
    again = Recorder(tmp_path, "c9", today=lambda: date(2026, 12, 14))  # a restart that day
    again.event("restarted")
    again.close()
    assert (tmp_path / "c9-2026-12-14.1.rrd").is_file()
    # decimation: a 1 mm grid of a unit-spaced surface keeps its area roughly, drops duplicates
    import trimesh

    box = trimesh.creation.box(extents=(40, 10, 4)).subdivide().subdivide().subdivide()
    soup_v = box.vertices[box.faces].reshape(-1, 3)
    soup_f = np.arange(len(soup_v)).reshape(-1, 3)
    v, f = decimate_mesh(soup_v, soup_f, 1.0)
    assert len(v) < len(soup_v) / 3 and 0 < len(f) <= len(box.faces)
    assert trimesh.Trimesh(v, f).area == pytest.approx(box.area, rel=0.1)


def test_symmetric_design_averages_mirror_bends():
    from geometry.elements import reverse_elements

    paper = design_dict(PAPER)["elements"]
    assert matching.is_symmetric(paper) and not matching.is_symmetric(
        design_dict(SPATIAL)["elements"]
    )
    measured = [dict(e) for e in paper]
    for e, a in zip([e for e in measured if e["kind"] == "B"], [59.0, 59.5, 60.4]):
        e["angle_deg"] = a
    for els in (measured, reverse_elements(measured)):
        m = matching.match_design(els, paper)
        assert m.direction == "symmetric"
        np.testing.assert_allclose(m.measured_deg, [59.7, 59.5, 59.7])
        np.testing.assert_allclose(m.deviation_deg, [-0.3, -0.5, -0.3])
    kept = matching.match_design(measured, paper, symmetric="as-scanned")
    assert kept.direction == "forward"
    np.testing.assert_allclose(kept.measured_deg, [59.0, 59.5, 60.4])


def test_run_from_the_file_name():
    from hairpin_watch.processor import run_from_name

    assert run_from_name("part-run-000012-a.stl") == 12
    assert run_from_name("RUN-3_cellA.ply") == 3
    assert run_from_name("2026-12-13_run-7.stl") == 7
    assert run_from_name("scan-0001.stl") is None
    assert run_from_name("rerun-5.stl") is None


def test_the_cheap_file_checks_carry_their_reject_kind(tmp_path):
    from hairpin_watch.measure import check_file
    from hairpin_watch.rejects import BadScan, RejectKind

    (tmp_path / "photo.jpg").write_bytes(b"\xff\xd8\xff\xe0")
    (tmp_path / "nothing.stl").write_bytes(b"")
    (tmp_path / "part.STL").write_bytes(b"solid x\nendsolid\n")
    with pytest.raises(BadScan) as wrong:
        check_file(tmp_path / "photo.jpg")
    assert wrong.value.kind is RejectKind.WRONG_FORMAT and "not a scan format" in wrong.value.reason
    with pytest.raises(BadScan) as empty:
        check_file(tmp_path / "nothing.stl")
    assert empty.value.kind is RejectKind.EMPTY and empty.value.reason == "empty file"
    check_file(tmp_path / "part.STL")  # the suffix in any case; content is the geometry's job


def test_the_scan_view_places_the_elements_of_a_part_with_a_length_not_measured():
    """A bend seen too little has no radius and its straights no length (the coverage contract):
    the view shares out what the measured elements leave of the centerline, never zero."""
    from hairpin_watch.scanview import element_spans

    full = [
        {"kind": "S", "length_mm": 20.0},
        {"kind": "B", "centerline_radius_mm": 10.0, "angle_deg": 90.0},  # 15.71 mm of arc
        {"kind": "S", "length_mm": 30.0},
    ]
    total_mm = 20.0 + 10.0 * np.pi / 2 + 30.0
    assert element_spans(full, 1001, total_mm).tolist() == element_spans(full, 1001).tolist()
    unseen = [{**full[0]}, {"kind": "B", "centerline_radius_mm": None, "angle_deg": 90.0},
              {"kind": "S", "length_mm": None}]  # fmt: skip
    spans = element_spans(unseen, 1001, total_mm)
    assert spans[0] == 0 and spans[-1] == 1000
    assert spans[1] == round(20.0 / total_mm * 1000)  # the measured straight where it is
    assert spans[2] - spans[1] == spans[3] - spans[2] > 300  # the rest shared, not drawn as none
