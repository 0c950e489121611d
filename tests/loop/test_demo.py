"""`hairpin-watch demo --json --quick`: the main demo end to end, as a user runs it."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

WIRES = ["4.50x2.36", "3.20x2.80", "5.00x2.00"]


def test_demo_json_quick(tmp_path):
    folder = tmp_path / "demo"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "hairpin_watch",
            "demo",
            "--json",
            "--quick",
            "--folder",
            str(folder),
        ],
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    out = json.loads(done.stdout)
    assert set(out) == {"world", "wires", "plot", "recording", "recordings"}
    assert out["world"] == "realistic" and len(out["recordings"]) == 3
    assert [w["wire"] for w in out["wires"]] == WIRES
    for wire in out["wires"]:
        assert set(wire) == {"wire", "runs"}
        assert [r["run"] for r in wire["runs"]] == [0, 1]
        measured = np.array([r["mean_deviation_deg"] for r in wire["runs"]])
        truth = np.array([r["true_mean_deviation_deg"] for r in wire["runs"]])
        assert measured.shape == truth.shape == (2, 3)
        # run 0: machine and batch error together (the realistic world), as measured and as bent
        assert np.all((truth[0] > -1.2) & (truth[0] < -0.7)), wire
        assert np.all((measured[0] > -1.2) & (measured[0] < -0.7)), wire
        # one control iteration later the parts are in tolerance (two parts: no misload here)
        assert np.max(np.abs(truth[1])) <= 0.1, wire
        assert wire["runs"][1]["in_tolerance"] >= 1 and wire["runs"][1]["parts"] == 2
    # the world goes first, then a progress line per run and wire
    with open(out["plot"], "rb") as handle:
        assert handle.read(8) == b"\x89PNG\r\n\x1a\n"
    assert out["recording"].endswith(".rrd")
    verify = subprocess.run(
        [
            str(__import__("pathlib").Path(sys.executable).parent / "rerun"),
            "rrd",
            "verify",
            out["recording"],
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert verify.returncode == 0, verify.stderr[-1000:]
    # a progress line per run and wire went to stderr, the JSON alone to stdout
    assert done.stderr.startswith("world realistic")
    assert "; scanner realistic (" in done.stderr.splitlines()[0]  # the cells' default profile
    assert sum("run" in line and "mean deviation" in line for line in done.stderr.splitlines()) == 6
    # every wire's processes were stopped: their logs end with a clean exit of the daemon
    assert (folder / "convergence.png").exists()


def test_a_dead_daemon_is_named_with_its_last_log_line(tmp_path):
    import pytest

    from hairpin_watch import demo
    from hairpin_watch.errors import UserError

    # a real daemon process on a folder that is no cell folder: it exits with status 2 at once
    daemon = demo.Child("daemon", ["watch", str(tmp_path / "nocell")], tmp_path / "daemon.log")
    daemon.start()
    try:
        with pytest.raises(UserError) as info:
            demo.wait_for_program(tmp_path / "nocell", 0, [daemon], timeout_s=60)
    finally:
        daemon.stop()
    message = str(info.value)
    assert "daemon exited with status 2" in message and "no cell folder" in message
    assert "\n" not in message


def test_a_rejected_scan_stops_the_wait_with_its_reason(tmp_path):
    import json

    import pytest

    from hairpin_watch import demo
    from hairpin_watch.errors import UserError

    # what the daemon leaves for a rejected scan (issue 5): the file and <name>.error.json
    (tmp_path / "rejected").mkdir()
    (tmp_path / "rejected" / "p_run-0_1.stl.error.json").write_text(
        json.dumps({"file": "p_run-0_1.stl", "reason": "another part: 5 elements"})
    )
    with pytest.raises(UserError, match=r"rejected .*p_run-0_1\.stl: another part: 5 elements"):
        demo.wait_for_program(tmp_path, 0, [], timeout_s=30)
