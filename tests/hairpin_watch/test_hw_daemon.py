"""The daemon as a library (Daemon.process_file, no observer): programs, rejects, duplicates,
runs of several parts, restarts. Real scans (geometry.sweep, geometry.scanner), real geometry
model, real metamodel, real SQLite."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hwkit import (
    PAPER,
    SPATIAL,
    comparable,
    design_dict,
    journal_rows,
    logged,
    make_cell,
    programs,
    write_part,
)

from hairpin_watch.daemon import Daemon
from hairpin_watch.program import validate_program
from hairpin_watch.runstats import run_statistics

ANGLE_TOL_DEG = 0.1  # geometry model vs the true bend angle of a synthetic scan


def sym(angles_deg):
    """The paper part reads the same from both ends: mirror bends are averaged."""
    a = np.asarray(angles_deg, float)
    return 0.5 * (a + a[::-1])


def expected_bend_deg(target_deg, design=PAPER):
    """The metamodel inverse at the targets, spec built here from the design file."""
    from models.runtime import Metamodel

    model = Metamodel.load()
    d = design_dict(design)
    w = d["wire"]
    m = d["material"]
    spec = []
    for e in d["elements"]:
        if e["kind"] == "B":
            width, height = (
                (w["height_mm"], w["width_mm"])
                if e["axis"] == "w"
                else (w["width_mm"], w["height_mm"])
            )
            spec.append(
                [
                    width,
                    height,
                    w["edge_radius_mm"],
                    e["radius_mm"],
                    m["youngs_modulus_gpa"],
                    m["swift_k_mpa"],
                ]
            )
    return np.asarray(model.inverse(np.asarray(target_deg, float), np.array(spec)).bend_deg)


def test_run0_then_a_good_scan_gives_the_next_program(tmp_path):
    cell = make_cell(tmp_path)
    with logged(cell), Daemon(cell) as d:
        run0 = json.loads((cell / "params" / "next.json").read_text())
        assert run0["run"] == 0 and run0["scans"] == []
        validate_program(run0)
        np.testing.assert_allclose(
            [op["bend_deg"] for op in run0["operations"]],
            expected_bend_deg([60, 60, 60]),
            atol=1e-6,
        )
        true_deg = np.array([59.3, 59.2, 59.4])
        scan = cell / "inbox" / "part-0001.stl"
        sha = write_part(scan, true_deg, seed=1)
        out = d.process_file(scan)
    assert (out.status, out.run, out.program_run) == ("accepted", 0, 1)
    doc = json.loads((cell / "params" / "next.json").read_text())
    assert doc == json.loads((cell / "params" / "run-000001.json").read_text())
    validate_program(doc)
    assert doc["run"] == 1 and doc["scans"] == [
        {"name": "part-0001.stl", "sha256": sha, "left_out": False}
    ]
    measured = np.array([c["measured_deg"] for c in doc["control"]])
    np.testing.assert_allclose(measured, sym(true_deg), atol=ANGLE_TOL_DEG)
    dev = np.array([c["deviation_deg"] for c in doc["control"]])
    np.testing.assert_allclose(dev, measured - 60.0, atol=1e-6)
    target = np.array([c["target_deg"] for c in doc["control"]])
    np.testing.assert_allclose(target, 60.0 - dev, atol=1e-6)
    np.testing.assert_allclose(
        [op["bend_deg"] for op in doc["operations"]], expected_bend_deg(target), atol=1e-5
    )
    assert [op["feed_mm"] for op in doc["operations"]] == [60.0, 25.0, 25.0]
    assert not any((cell / "inbox").iterdir()) and (cell / "archive" / "part-0001.stl").is_file()
    rows = journal_rows(cell)
    assert [(r["name"], r["sha256"], r["status"], r["run"]) for r in rows] == [
        ("part-0001.stl", sha, "accepted", 0)
    ]
    assert json.loads(rows[0]["features"])["measured_deg"] == pytest.approx(
        measured.tolist(), abs=1e-6
    )
    log = (cell / "hairpin-watch.log").read_text()
    assert "run 0 issued" in log and "accepted part-0001.stl" in log and "run 1 issued" in log


def _bad_files(cell, good_bytes: bytes, other_sha_path):
    inbox = cell / "inbox"
    (inbox / "empty.stl").write_bytes(b"")
    (inbox / "notes.txt").write_text("operator notes, not a scan\n")
    (inbox / "truncated.stl").write_bytes(good_bytes[: len(good_bytes) // 3])
    rng = np.random.default_rng(7)
    (inbox / "garbage.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\n" + rng.bytes(5000))
    return {
        "empty.stl": "empty",
        "notes.txt": "wrong-format",
        "truncated.stl": "unreadable",
        "garbage.ply": "unreadable",
    }


def test_each_bad_file_is_rejected_with_its_reason_and_good_ones_pass(tmp_path):
    cell = make_cell(tmp_path)
    inbox = cell / "inbox"
    staging = tmp_path / "staging"
    staging.mkdir()
    write_part(staging / "good-a.stl", [59.4, 59.4, 59.4], seed=2)
    expected = _bad_files(cell, (staging / "good-a.stl").read_bytes(), None)
    write_part(inbox / "other-part.stl", [60, 75, 45, 30], design=SPATIAL, seed=3)
    expected["other-part.stl"] = "another-part"
    write_part(inbox / "crazy.stl", [60.0, 75.0, 60.0], seed=4)  # 15 deg off: implausible
    expected["crazy.stl"] = "implausible-deviation"
    write_part(inbox / "part-run-000009.stl", [60, 60, 60], seed=5)  # no such run
    expected["part-run-000009.stl"] = "unknown-run"
    with logged(cell), Daemon(cell) as d:
        assert d.process_file(staging / "good-a.stl").program_run == 1
        before = (cell / "params" / "next.json").read_bytes()
        outcomes = {p.name: d.process_file(p) for p in sorted(inbox.iterdir())}
        assert (cell / "params" / "next.json").read_bytes() == before  # program unchanged
        write_part(inbox / "good-b.stl", [59.8, 59.7, 59.9], seed=6)
        assert d.process_file(inbox / "good-b.stl").program_run == 2
    for name, kind in expected.items():
        assert outcomes[name].status == "rejected", name
        assert outcomes[name].kind == kind, (name, outcomes[name].reason)
        report = json.loads((cell / "rejected" / f"{name}.error.json").read_text())
        assert report["kind"] == kind and report["reason"] == outcomes[name].reason
        assert (cell / "rejected" / name).is_file()
    assert "implausible deviation: BOP 2" in outcomes["crazy.stl"].reason
    assert "limit 10" in outcomes["crazy.stl"].reason
    assert "run 9" in outcomes["part-run-000009.stl"].reason
    # the reject names the file; its reason does not name it again (was "x.stl: x.stl: ...")
    for name in ("truncated.stl", "garbage.ply"):
        assert name not in outcomes[name].reason and outcomes[name].reason, outcomes[name].reason
    assert not any(inbox.iterdir())
    rows = {r["name"]: r for r in journal_rows(cell)}
    for name in expected:
        assert rows[name]["status"] == "rejected" and rows[name]["error"]
    assert sorted(programs(cell)) == [0, 1, 2]
    log = (cell / "hairpin-watch.log").read_text()
    assert all(f"rejected {name}" in log for name in expected)


def test_same_content_twice_has_one_effect(tmp_path):
    cell = make_cell(tmp_path)
    staging = tmp_path / "s"
    staging.mkdir()
    write_part(staging / "a.stl", [59.5, 59.5, 59.5], seed=8)
    shutil.copy(staging / "a.stl", staging / "a-copy.stl")
    with Daemon(cell) as d:
        first = d.process_file(staging / "a.stl")
        second = d.process_file(staging / "a-copy.stl")
        shutil.copy(cell / "archive" / "a.stl", cell / "inbox" / "a.stl")  # the very same file
        third = d.process_file(cell / "inbox" / "a.stl")
    assert (first.status, first.program_run) == ("accepted", 1)
    assert second.status == "duplicate" and "a.stl" in second.reason
    assert third.status == "duplicate"
    with Daemon(cell) as d:  # a bad file twice: rejected twice
        (staging / "bad.stl").write_bytes(b"solid nothing\nendsolid\n")
        shutil.copy(staging / "bad.stl", staging / "bad-again.stl")
        assert d.process_file(staging / "bad.stl").status == "rejected"
        assert d.process_file(staging / "bad-again.stl").status == "duplicate"
    report = json.loads((cell / "rejected" / "bad-again.stl.error.json").read_text())
    assert report["kind"] == "duplicate" and report["reason"].startswith("same content as bad.stl")
    assert sorted(programs(cell)) == [0, 1]
    assert [r["status"] for r in journal_rows(cell)] == [
        "accepted",
        "duplicate",
        "duplicate",
        "rejected",
        "duplicate",
    ]


def test_a_scan_rejected_for_its_name_is_taken_under_a_corrected_name(tmp_path):
    """unknown-run and ambiguous-part are the name's fault, not the content's (ambiguous-part's
    reason says "name its part in the file name"): the same content renamed is decided again,
    not a duplicate of the reject. Once it counted, a third copy is a duplicate of that."""
    cell = make_cell(tmp_path, parts_per_run=2)
    staging = tmp_path / "s"
    staging.mkdir()
    write_part(staging / "part_run-5_0.stl", [59.5, 59.5, 59.5], seed=8)
    shutil.copy(staging / "part_run-5_0.stl", staging / "part_run-0_0.stl")
    shutil.copy(staging / "part_run-5_0.stl", staging / "again.stl")
    with Daemon(cell) as d:
        named = d.process_file(staging / "part_run-5_0.stl")
        renamed = d.process_file(staging / "part_run-0_0.stl")
        third = d.process_file(staging / "again.stl")
    assert (named.status, named.kind) == ("rejected", "unknown-run")
    assert (renamed.status, renamed.run) == ("accepted", 0)
    assert third.status == "duplicate" and "part_run-0_0.stl (accepted)" in third.reason
    assert [r["status"] for r in journal_rows(cell)] == ["rejected", "accepted", "duplicate"]


def test_parts_per_run_mean_outlier_and_run_names(tmp_path):
    cell = make_cell(tmp_path, parts_per_run=4)
    staging = tmp_path / "s"
    staging.mkdir()
    parts = [[59.3, 59.4, 59.2], [59.4, 59.3, 59.3], [59.2, 59.3, 59.4], [59.3, 61.5, 59.3]]
    with logged(cell), Daemon(cell) as d:
        outs = []
        for i, angles in enumerate(parts):
            p = staging / f"p{i}-run-000000.stl"
            write_part(p, angles, seed=20 + i)
            outs.append(d.process_file(p))
        assert [o.program_run for o in outs] == [None, None, None, 1]
        late = staging / "late-run-000000.stl"
        write_part(late, [59.3, 59.3, 59.3], seed=30)
        assert d.process_file(late).program_run is None  # run 0 is closed: recorded only
    doc = programs(cell)[1]
    assert [s["left_out"] for s in doc["scans"]] == [False, False, False, True]
    assert "BOP 2 is +" in doc["scans"][3]["reason"] and doc["scans"][3]["left_out_bops"] == [2]
    rows = journal_rows(cell)
    dev = np.array([json.loads(r["features"])["deviation_deg"] for r in rows[:4]])
    # p3's misread middle bend is left out of that bend's mean, its outer bends count
    stats = run_statistics(dev, floor_deg=0.02, limit_sigma=5.0, max_deg=0.3)
    assert stats.bends_out[3].tolist() == [False, True, False]
    mean = [c["deviation_deg"] for c in doc["control"]]
    np.testing.assert_allclose(mean, stats.mean_deg, atol=1e-6)
    np.testing.assert_allclose(np.array(mean)[[0, 2]], dev[:, [0, 2]].mean(axis=0), atol=1e-6)
    truth = sym(np.mean(parts, axis=0)) - 60
    np.testing.assert_allclose(np.array(mean)[[0, 2]], truth[[0, 2]], atol=ANGLE_TOL_DEG)
    assert abs(mean[1] - (np.mean(parts[:3], axis=0)[1] - 60)) <= ANGLE_TOL_DEG
    assert [r["outlier"] for r in rows] == [0, 0, 0, 1, 0]
    assert rows[4]["status"] == "accepted" and rows[4]["run"] == 0
    assert "p3-run-000000.stl left out" in (cell / "hairpin-watch.log").read_text()


def test_restart_resumes_exactly(tmp_path):
    """Two daemons one after the other give the programs of one uninterrupted daemon."""
    staging = tmp_path / "s"
    staging.mkdir()
    angles = [[59.3, 59.2, 59.4], [59.9, 59.8, 60.1], [60.05, 59.95, 60.0], [60.0, 60.02, 59.97]]
    files = []
    for i, a in enumerate(angles):
        files.append(staging / f"scan-{i}.stl")
        write_part(files[-1], a, seed=40 + i)
    one = make_cell(tmp_path, name="one", parts_per_run=2)
    two = make_cell(tmp_path, name="two", parts_per_run=2)
    with Daemon(one) as d:
        for f in files:
            shutil.copy(f, one / "inbox" / f.name)
            d.process_file(one / "inbox" / f.name)
    for chunk in (files[:1], files[1:3], files[3:]):
        with Daemon(two) as d:
            for f in chunk:
                shutil.copy(f, two / "inbox" / f.name)
                d.process_file(two / "inbox" / f.name)
    p1, p2 = programs(one), programs(two)
    assert sorted(p1) == sorted(p2) == [0, 1, 2]
    for run in p1:
        assert comparable(p1[run]) | {"cell": ""} == comparable(p2[run]) | {"cell": ""}


def test_a_part_measured_from_its_other_end_is_matched_in_reverse(tmp_path):
    """The geometry model starts at the longer end leg; a design written from the shorter end
    is measured backwards and must be matched in reverse, bend by bend."""
    from geometry.elements import reverse_elements

    d = design_dict(SPATIAL)
    d["name"] = "spatial-from-the-short-end"
    d["elements"] = reverse_elements(d["elements"])  # first leg 40 mm, last 50 mm
    design = tmp_path / "backwards.json"
    design.write_text(json.dumps(d))
    cell = make_cell(tmp_path, design)
    true_deg = np.array([30.4, 45.3, 74.6, 59.5])  # design order: 30, 45, 75, 60
    with Daemon(cell) as dmn:
        scan = cell / "inbox" / "back.stl"
        write_part(scan, true_deg, design=design, seed=50, triangles=100_000)
        out = dmn.process_file(scan)
    assert (out.status, out.program_run) == ("accepted", 1), out.reason
    feats = json.loads(journal_rows(cell)[0]["features"])
    assert feats["direction"] == "reverse"
    np.testing.assert_allclose(feats["measured_deg"], true_deg, atol=ANGLE_TOL_DEG)
    np.testing.assert_allclose(
        feats["deviation_deg"], np.array(feats["measured_deg"]) - [30, 45, 75, 60], atol=1e-9
    )
    doc = programs(cell)[1]
    assert [op["axis"] for op in doc["operations"]] == ["w", "h", "w", "h"]


def test_gain_dead_band_and_the_validity_range_in_the_daemon(tmp_path):
    """cell.toml's law, gain and dead band act on the targets (eq. 1 at gain 0.5 here); a bend
    whose inverse leaves the metamodel's validity goes to the bound (clipped) with an alarm in
    the program and the log, and is measured on like any other (no freezing, no wind-up)."""
    d = design_dict(PAPER)
    d["elements"][5]["angle_deg"] = 89.5  # third bend: u would exceed 90 deg
    design = tmp_path / "steep.json"
    design.write_text(json.dumps(d))
    cell = make_cell(tmp_path, design, control={"law": "eq1", "gain": 0.5, "dead_band_deg": 0.25})
    with logged(cell), Daemon(cell) as dmn:
        run0 = programs(cell)[0]
        c0 = run0["control"]
        assert [c["inside_validity"] for c in c0] == [True, True, False]
        assert run0["operations"][2]["bend_deg"] == 90.0  # the bound, not the reference
        assert c0[2]["residual_deg"] < -0.5  # the model's angle at 90 deg falls short of 89.5
        assert len(run0["alarms"]) == 1 and "BOP 3" in run0["alarms"][0]
        assert "uses the bound" in run0["alarms"][0]
        scan = cell / "inbox" / "s.stl"
        write_part(scan, [59.2, 59.9, 89.0], design=design, seed=60)
        assert dmn.process_file(scan).program_run == 1
    doc = programs(cell)[1]
    assert doc["controller"]["law"] == "eq1" and doc["schema_version"] == 2
    dev = np.array([c["deviation_deg"] for c in doc["control"]])
    want = 60.0 - 0.5 * np.where(np.abs(dev) <= 0.25, 0.0, dev)
    np.testing.assert_allclose([c["target_deg"] for c in doc["control"]][:2], want[:2], atol=1e-6)
    assert abs(dev[0]) > 0.25 and abs(dev[1]) <= 0.25  # one bend moves, one is in the band
    assert doc["operations"][1]["bend_deg"] == run0["operations"][1]["bend_deg"]
    np.testing.assert_allclose(
        doc["operations"][0]["bend_deg"], expected_bend_deg([want[0], 60, 60], design)[0], atol=1e-5
    )
    # bend 2 bent at 90 deg came out at 89.0, above the model's angle there: its offset is
    # measured and half of it taken off the target; the die angle it needs is still beyond 90
    c2 = doc["control"][2]
    offset = 89.0 - (89.5 + c0[2]["residual_deg"])
    assert c2["target_deg"] == pytest.approx(89.5 - 0.5 * offset, abs=0.01)
    assert (c2["inside_validity"], doc["operations"][2]["bend_deg"]) == (False, 90.0)
    assert any("BOP 3" in a and "uses the bound" in a for a in doc["alarms"])
    assert "alarm: BOP 3" in (cell / "hairpin-watch.log").read_text()


def test_restart_replays_file_effects_of_a_committed_scan(tmp_path):
    """The journal committed a scan and its program, then the process died before the program
    files were written and the scan moved (the state is made by hand: the archived file put back,
    filed_at cleared, the program files deleted). A restart finishes exactly that."""
    import sqlite3

    from hairpin_watch.errors import UserError

    cell = make_cell(tmp_path)
    scan = cell / "inbox" / "c.stl"
    write_part(scan, [59.4, 59.3, 59.5], seed=70)
    with Daemon(cell) as d:
        assert d.process_file(scan).program_run == 1
        with pytest.raises(UserError, match="another hairpin-watch daemon"):
            Daemon(cell).start()
    want = (cell / "params" / "run-000001.json").read_text()
    shutil.move(cell / "archive" / "c.stl", scan)
    (cell / "params" / "run-000001.json").unlink()
    (cell / "params" / "next.json").unlink()
    db = sqlite3.connect(cell / "journal.sqlite")
    db.execute("UPDATE scans SET filed_at = NULL")
    db.commit()
    db.close()
    with Daemon(cell) as d:
        assert (cell / "params" / "run-000001.json").read_text() == want
        assert (cell / "params" / "next.json").read_text() == want
        out = d.process_backlog()
    assert [(o.name, o.status, o.recovered) for o in out] == [("c.stl", "accepted", True)]
    assert [r["name"] for r in journal_rows(cell)] == ["c.stl"]  # counted once
    assert sorted(programs(cell)) == [0, 1] and not any((cell / "inbox").iterdir())


@pytest.mark.parametrize("suffix,cloud", [(".ply", False), (".xyz", True), (".pcd", True)])
def test_mesh_and_point_cloud_formats(tmp_path, suffix, cloud):
    cell = make_cell(tmp_path)
    scan = cell / "inbox" / f"part{suffix}"
    write_part(scan, [59.4, 59.3, 59.6], seed=80, point_cloud=cloud)
    with Daemon(cell) as d:
        out = d.process_file(scan)
    assert (out.status, out.program_run) == ("accepted", 1), out.reason
    measured = [c["measured_deg"] for c in programs(cell)[1]["control"]]
    np.testing.assert_allclose(measured, [59.5, 59.3, 59.5], atol=ANGLE_TOL_DEG)


def test_symmetric_part_deviations_do_not_depend_on_the_pose(tmp_path):
    """The paper part on the scanner in eight random poses: whichever end the geometry model
    starts from, the program sees the mirror-averaged deviations."""
    cell = make_cell(tmp_path, parts_per_run=8)
    true_deg = np.array([59.0, 59.5, 60.3])
    with Daemon(cell) as d:
        for seed in range(8):
            scan = cell / "inbox" / f"pose-{seed}.stl"
            write_part(scan, true_deg, seed=90 + seed)
            d.process_file(scan)
    feats = [json.loads(r["features"]) for r in journal_rows(cell)]
    assert {f["direction"] for f in feats} == {"symmetric"}
    as_scanned = np.array([f["as_scanned_deg"] for f in feats])
    first_low = as_scanned[:, 0] < as_scanned[:, 2]
    assert first_low.any() and not first_low.all()  # both ends came first on the scanner
    for f in feats:
        np.testing.assert_allclose(f["measured_deg"], sym(true_deg), atol=ANGLE_TOL_DEG)
    doc = programs(cell)[1]
    np.testing.assert_allclose(
        [c["deviation_deg"] for c in doc["control"]], sym(true_deg) - 60, atol=ANGLE_TOL_DEG / 2
    )


def test_a_defect_is_an_internal_error_never_a_bad_scan(tmp_path):
    """An exception that says nothing about the file (here an IndexError, as a bug in the
    geometry model would raise on a good scan) rejects the scan as internal-error with the
    traceback in the log, keeps it in rejected/, and the next scan is taken as usual."""
    from hairpin_watch.measure import measure_file

    def defective_on_bug_stl(path):
        measurement = measure_file(path)  # the real geometry model
        if path.name == "bug.stl":
            return measurement.elements[len(measurement.elements)]  # IndexError
        return measurement

    cell = make_cell(tmp_path)
    write_part(cell / "inbox" / "bug.stl", [59.4, 59.4, 59.4], seed=100)
    write_part(cell / "inbox" / "good.stl", [59.6, 59.5, 59.6], seed=101)
    with logged(cell), Daemon(cell, measure=defective_on_bug_stl) as d:
        bug = d.process_file(cell / "inbox" / "bug.stl")
        good = d.process_file(cell / "inbox" / "good.stl")
    assert (bug.status, bug.kind) == ("rejected", "internal-error")
    assert bug.reason.startswith("internal error: IndexError")
    assert (cell / "rejected" / "bug.stl").is_file()
    report = json.loads((cell / "rejected" / "bug.stl.error.json").read_text())
    assert report["kind"] == "internal-error"
    log = (cell / "hairpin-watch.log").read_text()
    assert "internal error on bug.stl" in log and "Traceback" in log and "IndexError" in log
    assert (good.status, good.program_run) == ("accepted", 1)


def test_a_scan_whose_bend_is_seen_too_little_for_its_radius_is_accepted_with_it_null(tmp_path):
    """A good 3-D part of a realistic loop once rejected whole ("bend 4: 28 % of its section
    seen, 30 % needed"; benchmarks/data/loop_rejects), rebuilt bit for bit from its record:
    accepted and its angles used as any part's (the next program), the journal keeps that bend's
    radius and section and its straights' length errors null, the log warns with the reason, and
    the shift report (its SPC charts) takes the part. (The demo's 5.00 x 2.00 part, this test's
    first scan, reads its bend 2 whole since scanner spikes are dropped before the box passes.)"""
    from hairpin_watch.shift_report import write_report
    from plant_fmu.cell import bent_elements, scan_bytes

    rejects = Path(__file__).resolve().parents[2] / "benchmarks" / "data" / "loop_rejects"
    name = "ctl3-loop-seed0-spatial-p_run-7_4"
    record = json.loads((rejects / f"{name}.truth.json").read_text())[0]
    design = rejects / f"{name}.design.json"
    results = [
        {"final_angle_deg": a, "final_radius_mm": r}
        for a, r in zip(record["final_angle_deg"], record["final_radius_mm"])
    ]
    designed = design_dict(design)["elements"]
    part = bent_elements(designed, results, record["wire"])
    cell = make_cell(tmp_path, design)
    scan = cell / "inbox" / "part.stl"
    seed = int(record["scan_seed"])
    scan.write_bytes(scan_bytes(part, record["wire"], seed=seed, profile="realistic"))
    with logged(cell), Daemon(cell) as d:
        out = d.process_file(scan)
    assert (out.status, out.program_run) == ("accepted", 1)
    features = json.loads(journal_rows(cell)[0]["features"])
    assert [r is None for r in features["radius_mm"]] == [False, False, False, True]
    assert features["section"][3]["inner_width_mm"] is None
    assert features["section"][0]["inner_width_mm"] is not None
    assert [v is None for v in features["verdict"]["length_error_mm"]] == [False] * 3 + [True] * 2
    reference_deg = [e["angle_deg"] for e in designed if e["kind"] == "B"]
    true_deviation_deg = np.asarray(record["final_angle_deg"]) - reference_deg
    np.testing.assert_allclose(features["deviation_deg"], true_deviation_deg, atol=0.05)
    reason = "bend 4: 28 % of its section seen, 30 % needed for its radius, its section and the"
    (line,) = [s for s in (cell / "hairpin-watch.log").read_text().splitlines() if "accepted" in s]
    assert "WARN" in line and f"not measured: {reason}" in line
    assert "part.stl" in write_report(cell, tmp_path / "report.html").read_text(encoding="utf-8")
