"""Review: the recording as the real Rerun viewer opens it, the shift report as headless Chromium
renders it, and the SPC rule on data whose truth is known.

One small cell is run once for the module (the real daemon in-process, real scans, three parts per
run, a reject, a part in tolerance that its run's mean leaves out, a part 0.5 deg short on one
bend).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from datetime import date
from pathlib import Path

import numpy as np
import pytest
from hwkit import entity_columns, make_cell, write_part

from hairpin_watch import headless, spc

MISSING = headless.missing()
needs_binaries = pytest.mark.skipif(
    bool(MISSING), reason=f"not installed: {', '.join(MISSING)} (.ci/system-deps installs them)"
)
DAY = date(2026, 12, 15)
#: per scan the three bend angles as bent (reference 60 deg, tolerance +-0.1)
PARTS = [
    [59.30, 59.40, 59.20],  # run 0, out of tolerance on every bend (scans 1, 2; the reject 3; 4)
    [59.35, 59.45, 59.30],
    [59.40, 59.35, 59.30],
    [60.00, 60.00, 60.00],  # run 1 (scans 5 to 7)
    [60.01, 59.99, 60.00],
    [60.00, 60.08, 60.00],  # in tolerance, but 0.08 deg from the run's median: left out
    [59.50, 60.00, 60.00],  # run 2 (scans 8 to 10): an end bend half a degree short: OUT
    [60.00, 60.02, 59.99],
    [60.00, 59.99, 60.01],
    [60.00, 75.00, 60.00],  # scan 11: BOP 2 15 deg off (limit 10): rejected, its mesh recorded
]


@pytest.fixture(scope="module")
def review_cell(tmp_path_factory) -> Path:
    from hairpin_watch.daemon import Daemon

    root = tmp_path_factory.mktemp("review")
    cell = make_cell(
        root,
        parts_per_run=3,
        name="rev",
        recording={"mesh_every": 0},
        control={"outlier_deg": 0.05},
    )
    staging = root / "staging"
    staging.mkdir()
    for i, angles in enumerate(PARTS):
        write_part(staging / f"p{i}.stl", angles, seed=40 + i)
    (staging / "bad.stl").write_bytes(b"solid x\nfacet normal 0 0\n")
    with Daemon(cell, today=lambda: DAY) as d:
        for name in ["p0.stl", "p1.stl", "bad.stl"] + [f"p{i}.stl" for i in range(2, 10)]:
            shutil.move(staging / name, cell / "inbox" / name)
            assert d.process_file(cell / "inbox" / name) is not None
    return cell


def _recording(cell: Path) -> Path:
    (rrd,) = sorted((cell / "recordings").glob("*.rrd"))
    return rrd


@needs_binaries
def test_the_viewer_opens_the_recording_on_the_scan_timeline_with_the_review_views(
    review_cell, tmp_path
):
    with headless.rerun_viewer([_recording(review_cell)], window="1600x1000") as viewer:
        state = viewer.get_state()
        (recording,) = state.recordings
        assert recording.current_timeline == "scan"
        scan = next(t for t in recording.timelines if t.name == "scan")
        assert (scan.start, scan.end) == (0, 11)  # every scan a step (the rejects' too)
        views = {v.name: v for v in state.views}
        for k in (1, 2, 3):
            (deviation,) = [v for n, v in views.items() if n.startswith(f"BOP {k} deviation")]
            assert deviation.view_class == "TimeSeries" and deviation.origin == f"/deviation/BOP{k}"
        assert views["warnings and rejects"].view_class == "TextLog"
        assert views["program sent"].view_class == "TextDocument"
        (part,) = [v for v in state.views if v.view_class == "3D"]
        assert part.origin == "/part" and not part.reports
        assert not [v.name for v in state.views if v.reports]  # every view draws
        viewer.set_time("scan", sequence=5, play_state="paused")
        shot = tmp_path / "viewer.png"
        viewer.save_screenshot(str(shot))
    from PIL import Image

    image = np.asarray(Image.open(shot).convert("RGB"), dtype=float)
    assert image.shape[1] >= 1600 and image.std() > 10  # a drawn window, not a black one


def _page(cell: Path, tmp_path: Path):
    from hairpin_watch.shift_report import write_report

    html = write_report(cell, tmp_path / "report.html")
    text = html.read_text(encoding="utf-8")
    assert "http://" not in text and "https://" not in text  # self-contained: nothing to fetch
    return headless.chromium_page(html)


@needs_binaries
def test_the_shift_report_renders_and_marks_the_part_out_of_tolerance(review_cell, tmp_path):
    from lxml import html as lxml_html

    page = _page(review_cell, tmp_path)
    assert page.errors == []
    tree = lxml_html.fromstring(page.dom)
    rows = tree.xpath('//table[@id="parts"]/tbody/tr')
    by_name = {r.xpath('string(td[contains(@class, "name")])'): r for r in rows}
    assert sorted(by_name) == [f"p{i}.stl" for i in range(9)]  # p9 was rejected
    out = by_name["p6.stl"]
    assert "out" in out.get("class").split()
    # a symmetric part: which end bend it is depends on how it lay on the scanner
    assert out.xpath('string(td[contains(@class, "verdict")])') in ("OUT (BOP 1)", "OUT (BOP 3)")
    assert len(out.xpath('td[contains(@class, "red")]')) == 1  # the failing bend's cell is red
    assert by_name["p7.stl"].get("class").split() == ["in"]
    left = by_name["p5.stl"]
    assert left.get("class").split() == ["in", "leftout"] and "left out" in left.text_content()
    # written by the page's script as the browser ran it
    assert tree.xpath('string(//*[@id="out-count"])') == "4 of 9 part(s) out of tolerance"
    rejects = [r.text_content() for r in tree.xpath('//table[@id="rejects"]/tbody/tr')]
    assert len(rejects) == 2 and "bad.stl" in rejects[0] and "unreadable" in rejects[0]
    assert "p9.stl" in rejects[1] and "implausible deviation: BOP 2" in rejects[1]
    assert len(tree.xpath('//table[@id="programs"]/tbody/tr')) == 4  # runs 0 to 3
    charts = tree.xpath('//img[@class="chart"]/@src')
    assert len(charts) == 3 and all(c.startswith("data:image/svg+xml;base64,") for c in charts)


@needs_binaries
def test_a_console_error_is_caught(tmp_path):
    """The check above would see a page that fails: its errors are reported."""
    bad = tmp_path / "bad.html"
    bad.write_text("<html><body><script>console.error('boom'); missing();</script></body></html>")
    page = headless.chromium_page(bad)
    assert page.errors[0] == "boom" and "missing is not defined" in page.errors[1]


def test_the_closed_recording_is_compacted_and_logs_meshes_only_where_asked(review_cell):
    rrd = _recording(review_cell)
    rerun = Path(sys.executable).parent / "rerun"
    stats = subprocess.run(
        [str(rerun), "rrd", "stats", str(rrd)], capture_output=True, text=True, timeout=120
    )
    assert stats.returncode == 0 and "unoptimized" not in stats.stdout + stats.stderr
    from rerun.chunk import RrdReader

    store = RrdReader(str(rrd)).stream().collect()
    meshes = set()
    for chunk in store.stream().filter(content="/part/measured/mesh").to_chunks():
        rb = chunk.to_record_batch()
        if "Mesh3D:vertex_positions" in rb.schema.names:
            positions = rb.column("Mesh3D:vertex_positions").to_pylist()
            meshes |= {s for s, v in zip(rb.column("scan").to_pylist(), positions) if v}
    # mesh_every 0: the meshes of the parts out of tolerance (scans 1, 2, 4, 8) and of the
    # part left out of its run's mean (7, logged when its run closed); the reject (3) has none
    assert meshes == {1, 2, 4, 7, 8}
    rejected = entity_columns([rrd], "/part/rejected/**")
    assert "Mesh3D:vertex_positions" in rejected["/part/rejected/mesh"]  # p9's, as scanned
    assert "LineStrips3D:strips" in entity_columns([rrd], "/part/**")["/part/nominal"]


def test_status_prints_the_spc_of_every_bend(review_cell):
    done = subprocess.run(
        [sys.executable, "-m", "hairpin_watch", "status", str(review_cell), "--json"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    chart = json.loads(done.stdout)["spc"]
    assert [b["bop"] for b in chart["bends"]] == [1, 2, 3]
    assert chart["bends"][0]["run"] == 2 and "limits from the first" in chart["rule"]


def test_spc_limits_and_capability_on_data_of_known_sigma():
    """Subgroups drawn with a known spread: the limits, Cp and Cpk come out as the textbook
    says; a shifted run is out of control; a change starts a new segment."""
    rng = np.random.default_rng(7)
    sigma, tol, m = 0.02, np.array([0.1, 0.1]), 6
    groups = {r: rng.normal(0.0, sigma, (m, 2)) for r in range(40)}
    groups[0] += -1.0  # the open-loop run 0: left out of the base
    groups[30] += 0.08  # a shift: beyond 3 sigma / sqrt(6) = 0.0245
    groups |= {r: rng.normal(0.05, sigma, (m, 2)) for r in range(32, 80)}  # after a change
    chart = spc.chart(groups, [32], tol)
    assert chart.segments == [0, 32]
    first = [p for p in chart.runs if p.segment == 0]
    assert not first[0].base and all(p.base for p in first[1 : 1 + spc.BASE_RUNS])
    at = first[20]
    assert at.ucl_deg is not None and at.lcl_deg is not None
    half_width = (at.ucl_deg - at.lcl_deg) / 2
    assert np.allclose(half_width, 3 * sigma / np.sqrt(m), rtol=0.35)
    assert chart.runs[30].out_of_control.all() and not first[25].out_of_control.any()
    assert first[-1].cp == pytest.approx(2 * 0.1 / (6 * sigma), rel=0.2)  # 1.67
    last = chart.runs[-1]
    assert last.segment == 32 and last.center_deg == pytest.approx([0.05, 0.05], abs=0.02)
    assert last.cpk == pytest.approx((0.1 - 0.05) / (3 * sigma), rel=0.3)  # 0.83


def test_spc_counts_a_left_out_part_on_its_other_bends(tmp_path):
    """A part whose run's mean left one bend out (a misload) stays in the SPC subgroups of its
    other bends, as the controller counts it; a part of an older journal left out without saying
    which bends is left out whole; a bend of one part has an X limit but no spread and no s
    limit."""
    from hairpin_watch.journal import Journal

    journal = Journal(tmp_path / "journal.sqlite")
    errors = {0: [[-1.0, -1.0], [-1.0, -1.0]], 1: [[0.01, 0.02], [0.03, 0.8], [0.02, 0.00]]}
    for run, parts in errors.items():
        journal.add_run(run, state={}, program={"part": "p", "run": run}, created_at="t")
        ids = []
        for k, e in enumerate(parts):
            features = {"verdict": {"bend_error_deg": e}}
            ids.append(
                journal.add_scan(
                    name=f"r{run}-{k}",
                    sha256=f"{run}{k}",
                    status="accepted",
                    run=run,
                    features=features,
                    design="p",
                )
            )
        scans = [{"name": f"r{run}-{k}", "left_out": False} for k in range(len(parts))]
        if run == 1:
            scans[1] |= {"left_out": True, "left_out_bops": [2], "reason": "misload"}
            journal.mark_outliers([ids[1]])
        journal.close_run(run, {"scans": scans, "changes": []}, design="p")
    groups, last = spc.subgroups(journal, "p")
    assert groups[1].shape == (3, 2) and np.isnan(groups[1][1, 1])
    point = spc.chart(groups, [], np.array([0.1, 0.1]), last).runs[1]
    assert point.n.tolist() == [3, 2]
    assert np.allclose(point.xbar_deg, [0.02, 0.01])
    assert np.allclose(point.s_deg, [0.01, np.std([0.02, 0.0], ddof=1)])
    # an older journal: the closing names no bends, so the part is left out whole
    journal.db.execute("UPDATE runs SET closing = ? WHERE run = 1", ['{"scans": []}'])
    groups, _ = spc.subgroups(journal, "p")
    assert groups[1].shape == (2, 2) and np.isfinite(groups[1]).all()
    full = {r: np.array([[0.0, 0.1], [0.1, 0.2]]) for r in range(5)}
    one = spc.chart(full | {5: np.array([[0.0, np.nan], [0.1, 0.2]])}, [], np.array([0.1, 0.1]))
    last_point = one.runs[-1]
    assert last_point.n.tolist() == [2, 1] and last_point.ucl_deg is not None
    assert np.isfinite(last_point.ucl_deg).all()  # one part: still an X limit (individuals)
    assert last_point.s_ucl_deg is not None and np.isnan(last_point.s_ucl_deg[1])  # no s limit
    assert not last_point.out_of_control.any()
