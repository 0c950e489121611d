"""Files that are no hairpin: exit status 2, one line on stderr, {"error": ...} with --json."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from geometry import accuracy, scanner, sweep
from geometry.wire import scanned_wire
from hairpin_watch.cli import main


def _wire_mesh():
    els, wire = accuracy.CASES["paper_3x60"]
    return sweep.sweep_mesh(els, scanned_wire(wire), target_triangles=30_000)


def _make(kind: str, tmp_path):
    p = tmp_path / f"{kind}.stl"
    if kind == "empty":
        p.write_bytes(b"")
    elif kind == "corrupt":
        p.write_bytes(np.random.default_rng(0).bytes(5000))
    elif kind == "truncated":
        data = _wire_mesh().export(file_type="stl")
        p.write_bytes(data[: len(data) // 2])
    elif kind == "cube":
        cube = trimesh.creation.box(extents=(20, 20, 20))
        for _ in range(6):  # dense enough to be judged by its shape
            cube = cube.subdivide()
        cube.export(p)
    elif kind == "metres":
        m = _wire_mesh()
        m.apply_scale(0.001)
        m.export(p)
    elif kind == "two_wires":
        a = _wire_mesh()
        b = a.copy()
        b.apply_translation((0.0, 0.0, 40.0))
        trimesh.util.concatenate([a, b]).export(p)
    elif kind == "plate":
        trimesh.creation.box(extents=(100, 30, 2.5)).subdivide_to_size(0.4).export(p)
    elif kind == "short_block":
        # a wire-sized block too short to leave a section clear of its end faces
        block = trimesh.creation.box(extents=(5.0, 2.5, 12.0))
        block.subdivide_to_size(0.15, max_iter=40).export(p)
    elif kind == "round_wire":
        cyl = trimesh.creation.cylinder(radius=1.5, height=100, sections=64)
        cyl.subdivide_to_size(0.3).export(p)
    elif kind == "wrong_suffix":
        p = tmp_path / "part.txt"
        p.write_text("hello")
    elif kind == "obj_garbage":
        p = tmp_path / "part.obj"
        p.write_text("this is no obj\n")
    return p


KINDS = [
    "empty",
    "corrupt",
    "truncated",
    "cube",
    "metres",
    "two_wires",
    "plate",
    "round_wire",
    "short_block",
    "wrong_suffix",
    "obj_garbage",
]


@pytest.mark.parametrize("kind", KINDS)
def test_bad_file_exit_2_json(kind, tmp_path, capsys):
    path = _make(kind, tmp_path)
    rc = main(["analyze", str(path), "--json"])
    out, err = capsys.readouterr()
    assert rc == 2
    msg = json.loads(out)["error"]
    assert msg and "\n" not in msg
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_bad_file_subprocess_no_traceback(tmp_path):
    path = _make("cube", tmp_path)
    proc = subprocess.run(
        [sys.executable, "-m", "hairpin_watch", "analyze", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


def test_table_output(tmp_path, capsys):
    els, wire = accuracy.CASES["spatial_4bend"]
    mesh = sweep.sweep_mesh(els, scanned_wire(wire), target_triangles=60_000)
    res = scanner.scan(mesh, seed=1)
    path = scanner.write_scan(res, tmp_path / "part.stl")
    assert main(["analyze", str(path)]) == 0
    out = capsys.readouterr().out
    assert "B_w small R" in out and "B_h large R" in out
    assert out.count("\n") >= 10


@pytest.fixture(scope="module")
def good_scan(tmp_path_factory):
    els, wire = accuracy.CASES["paper_3x60"]
    mesh = sweep.sweep_mesh(els, scanned_wire(wire), target_triangles=80_000)
    path = tmp_path_factory.mktemp("good") / "part.stl"
    return scanner.write_scan(scanner.scan(mesh, seed=3), path)


@pytest.mark.parametrize(
    "module, name, exc",
    [
        ("geometry.io", "largest_component", IndexError),
        ("geometry.passes", "fit_keystones", np.linalg.LinAlgError),
        ("geometry.features", "fillet_fit", ZeroDivisionError),
    ],
)
def test_a_fault_inside_the_analysis_is_no_bad_scan(good_scan, monkeypatch, module, name, exc):
    """A defect in the geometry code propagates as itself: it is never reported as a bad part."""
    import importlib

    from geometry.analyze import analyze_file
    from geometry.errors import ScanError

    analyze_file(good_scan)  # the scan itself is fine

    def fault(*args, **kwargs):
        raise exc("injected fault")

    monkeypatch.setattr(importlib.import_module(module), name, fault)
    with pytest.raises(exc, match="injected fault") as info:
        analyze_file(good_scan)
    assert not isinstance(info.value, ScanError)


@pytest.fixture(scope="module")
def one_sided_scan(tmp_path_factory):
    els, wire = accuracy.CASES["paper_3x60"]
    mesh = sweep.sweep_mesh(els, scanned_wire(wire), target_triangles=80_000)
    path = tmp_path_factory.mktemp("one") / "part.stl"
    return scanner.write_scan(scanner.scan(mesh, seed=3, views=3), path)


def test_a_one_sided_scan_needs_the_nominal_wire_on_the_command_line(one_sided_scan, capsys):
    assert main(["analyze", str(one_sided_scan), "--json"]) == 2
    out, err = capsys.readouterr()
    assert "nominal wire" in json.loads(out)["error"] and len(err.strip().splitlines()) == 1
    assert main(["analyze", str(one_sided_scan), "--json", "--wire", "4.5x2.36r0.7"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["wire_from_nominal"] == ["width_mm"] and 0.3 < d["section_coverage"] < 0.9
    bend = next(e for e in d["elements"] if e["kind"] == "B")
    assert {"inner_width_mm", "outer_width_mm", "section_height_mm", "keystone_ratio"} <= set(bend)
    assert abs(bend["angle_deg"] - 60.0) < 0.05
    design = "samples/designs/paper_3x60.json"
    assert main(["analyze", str(one_sided_scan), "--design", design]) == 0
    assert "inner mm" in capsys.readouterr().out


@pytest.mark.parametrize("spec", ["4.5x2.36", "4.5by2.36r0.7", "4.5x2.36r1.5"])
def test_a_bad_wire_spec_is_one_line(one_sided_scan, capsys, spec):
    assert main(["analyze", str(one_sided_scan), "--wire", spec]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
