"""The commands init / watch / status as a user runs them, the CAD reference, the samples."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
from hwkit import PAPER, REPO, SPATIAL, design_dict, make_cell, write_part

from hairpin_watch.config import load_config
from hairpin_watch.errors import UserError


def hw(*args, check=True):
    done = subprocess.run(
        [sys.executable, "-m", "hairpin_watch", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=str(REPO),
        timeout=300,
    )
    if check and done.returncode != 0:
        raise AssertionError(f"hairpin-watch {args} -> {done.returncode}\n{done.stderr}")
    return done


def test_init_watch_once_status(tmp_path):
    cell = tmp_path / "cell-a"
    out = json.loads(hw("init", cell, "--design", SPATIAL, "--parts-per-run", "2", "--json").stdout)
    assert out["part"] == "spatial-4bend" and out["bends"] == 4
    assert sorted(p.name for p in cell.iterdir()) == [
        "archive",
        "cell.toml",
        "design.json",
        "inbox",
        "journal.sqlite",
        "params",
        "recordings",
        "rejected",
    ]
    cfg = load_config(cell)
    assert (cfg.name, cfg.parts_per_run, cfg.watch["observer"]) == ("cell-a", 2, "native")
    assert cfg.wire == design_dict(SPATIAL)["wire"]
    again = hw("init", cell, "--design", SPATIAL, check=False)
    assert again.returncode == 2 and "exists already" in again.stderr
    write_part(
        cell / "inbox" / "one.stl",
        [59.5, 74.5, 44.8, 29.9],
        design=SPATIAL,
        seed=0,
        triangles=100_000,
    )
    (cell / "inbox" / "junk.obj").write_text("v 0 0\nf 1 2 3\n")
    hw("watch", cell, "--once")
    status = json.loads(hw("status", cell, "--json").stdout)
    assert status["latest_run"] == 0 and status["parts_measured"] == 1
    assert status["counts"] == {"accepted": 1, "rejected": 1}
    assert status["recent_rejects"][0]["name"] == "junk.obj" and status["queue"] == []
    assert [b["bend_deg"] for b in status["bends"]] == [
        op["bend_deg"]
        for op in json.loads((cell / "params" / "next.json").read_text())["operations"]
    ]
    verdicts = status["verdicts"]  # the part is 0.5 deg under on bend 0, 0.5 on bend 1, ...
    assert (verdicts["run"], verdicts["parts"], verdicts["in_tolerance"]) == (0, 1, 0)
    assert verdicts["out"][0]["name"] == "one.stl"
    assert verdicts["out"][0]["failures"][0].startswith("BOP 1 -0.49")
    assert status["controller"]["law"] == "kalman" and status["batch"] is None
    (cell / "inbox" / "waiting.stl").write_bytes(b"x")
    text = hw("status", cell).stdout
    assert text.splitlines()[0] == "cell cell-a: part spatial-4bend, scans 1 accepted, 1 rejected"
    assert "latest program: run 0" in text and "1 of 2 part(s)" in text
    assert "controller: kalman" in text and "verdicts of run 0: 0 of 1 part(s) in tolerance" in text
    assert "one.stl: out of tolerance: BOP 1 -0.49" in text
    assert "queue: 1 file(s) in inbox (waiting.stl)" in text and "junk.obj" in text
    log = (cell / "hairpin-watch.log").read_text()
    assert "run 0 issued" in log and "rejected junk.obj" in log


def test_status_of_a_cell_without_opc_ua_does_not_load_the_opc_ua_stack(tmp_path):
    # an engineer's `status` is a quick look: asyncua alone took 0.9 s to import
    cell = make_cell(tmp_path)
    code = (
        "import sys; from hairpin_watch.cli import main; rc = main(['status', sys.argv[1]]); "
        "print('asyncua loaded' if 'asyncua' in sys.modules else 'no asyncua', rc)"
    )
    done = subprocess.run(
        [sys.executable, "-c", code, str(cell)], capture_output=True, text=True, cwd=str(REPO)
    )
    assert done.stdout.strip().endswith("no asyncua 0"), done.stdout + done.stderr


def test_watch_refuses_programs_the_journal_does_not_know(tmp_path):
    cell = make_cell(tmp_path)
    (cell / "params" / "next.json").write_text("{}")
    done = hw("watch", cell, "--once", check=False)
    assert done.returncode == 2 and "journal does not know" in done.stderr


def test_a_report_into_a_folder_that_is_not_there_names_the_users_path(tmp_path):
    """The one line names the file the user asked for, not the temporary file beside it."""
    cell = make_cell(tmp_path)
    out = tmp_path / "no-such-folder" / "shift.html"
    done = hw("report", cell, "--out", out, check=False)
    assert done.returncode == 2 and not out.parent.exists()
    assert done.stderr == f"hairpin-watch report: error: no such file or directory: {out}\n"


def test_watch_refuses_a_changed_design(tmp_path):
    cell = make_cell(tmp_path)
    hw("watch", cell, "--once")
    shutil.copy(SPATIAL, cell / "design.json")
    done = hw("watch", cell, "--once", check=False)
    assert done.returncode == 2 and "no longer the design" in done.stderr


def test_design_from_a_cad_stl(tmp_path):
    """init --design part.stl: the reference elements come from the geometry model."""
    from geometry import sweep
    from geometry.wire import scanned_wire

    d = design_dict(PAPER)
    mesh = sweep.sweep_mesh(d["elements"], scanned_wire(d["wire"]), target_triangles=80_000)
    stl = tmp_path / "paper_cad.stl"
    mesh.export(stl)
    cell = tmp_path / "cad-cell"
    hw("init", cell, "--design", stl)
    got = json.loads((cell / "design.json").read_text())
    assert got["name"] == "paper_cad"
    assert [e["kind"] for e in got["elements"]] == [e["kind"] for e in d["elements"]]
    bends = [e for e in got["elements"] if e["kind"] == "B"]
    np.testing.assert_allclose([b["angle_deg"] for b in bends], 60.0, atol=0.2)
    np.testing.assert_allclose([b["radius_mm"] for b in bends], 4.0, atol=0.25)
    for key in ("width_mm", "height_mm"):  # conductor = what the CAD shows - 2 x coating
        assert got["wire"][key] == pytest.approx(d["wire"][key], abs=0.05)
    assert got["wire"]["coating_mm"] == 0.1
    # cell.toml may name the CAD model itself: the daemon analyzes it at start
    toml = cell / "cell.toml"
    toml.write_text(toml.read_text().replace('design = "design.json"', f'design = "{stl}"'))
    hw("watch", cell, "--once")
    run0 = json.loads((cell / "params" / "next.json").read_text())
    assert run0["part"] == "paper_cad" and len(run0["operations"]) == 3
    np.testing.assert_allclose([op["die_radius_mm"] for op in run0["operations"]], 4.0, atol=0.25)


def test_a_scan_from_one_side_asks_each_command_for_the_wire_its_own_way(tmp_path):
    """The geometry model says a one-sided scan needs the nominal wire; analyze names its options
    for it, init --design says a design is measured off the whole part: one line each, rc 2."""
    from geometry import accuracy, artifacts, scanner

    els, wire = accuracy.CASES["paper_3x60"]
    s = artifacts.make_scan(els, wire, artifacts.ARTIFACTS["one-sided"], seed=7)
    stl = scanner.write_scan(s.result, tmp_path / "one_side.stl")
    done = hw("analyze", stl, check=False)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "never seen whole" in done.stderr and "--wire WxHrR or --design FILE" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    done = hw("init", tmp_path / "cell", "--design", stl, check=False)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "a design is measured off the whole part" in done.stderr and "--wire" not in done.stderr
    assert not (tmp_path / "cell").exists()
    wire_arg = "{width_mm}x{height_mm}r{edge_radius_mm}".format(**wire)
    assert "never seen" not in hw("analyze", stl, "--wire", wire_arg).stdout


def test_samples_cell_toml_and_systemd_unit(tmp_path):
    shutil.copytree(REPO / "samples" / "designs", tmp_path / "designs")
    shutil.copy(REPO / "samples" / "cell.toml", tmp_path / "cell.toml")
    cfg = load_config(tmp_path)
    assert cfg.parts_per_run == 6 and cfg.design_path.is_file()
    unit = (REPO / "samples" / "hairpin-watch@.service").read_text()
    assert (
        "ExecStart=/opt/hairpin-watch/.venv/bin/hairpin-watch watch /srv/hairpin-watch/%i" in unit
    )
    assert "KillSignal=SIGTERM" in unit and "RestartPreventExitStatus=2" in unit
    (tmp_path / "cell.toml").write_text("[cell]\nparts_per_run = 0\n")
    with pytest.raises(UserError, match="parts_per_run"):
        load_config(tmp_path)
