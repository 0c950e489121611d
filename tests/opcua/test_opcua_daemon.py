"""The OPC UA hand-off wired into the daemon (issue 13 part 5), all real processes on loopback: a
cell with ``[opcua]``, ``hairpin-watch watch``, and the virtual cell as the machine
(``hairpin-watch cell --opcua``) that bends with the programs it receives; then the machine down
while the cell goes on bending from the folder, and a machine (``hairpin-watch opcua serve``) back
on the same job store: every program reaches it once, in run order, the bytes of its
``params/`` file."""

from __future__ import annotations

import hashlib
import json
import signal
import socket
import subprocess
import sys
from pathlib import Path

from hairpin_watch.cellfolder import cell_status, create_cell
from hairpin_watch.opcua_handoff import read_status
from plant_fmu.opcua_machine import JobBook
from plant_fmu.opcua_security import provision_pair
from plant_fmu.truth import read_truth

REPO = Path(__file__).resolve().parents[2]
PAPER = REPO / "samples" / "designs" / "paper_3x60.json"
PY = sys.executable


def _free_port() -> int:
    """A free port below the kernel's ephemeral range: the test needs it free for minutes while
    the machine is down, and a port bound by 0 would be one the kernel hands out to outgoing
    connections (another worker's) meanwhile."""
    import random

    low = int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    for port in random.Random().sample(range(max(1024, low - 8000), low), 200):
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    raise AssertionError("no free port below the ephemeral range")


def _wait(predicate, timeout_s: float, what: str):
    import time

    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def _hw(*argv: str, log: Path) -> subprocess.Popen:
    with open(log, "wb") as out:
        return subprocess.Popen(
            [PY, "-m", "hairpin_watch", *argv], stdout=out, stderr=subprocess.STDOUT, cwd=REPO
        )


def _acknowledged(cell: Path) -> int:
    record = cell / "opcua" / "handoff.sqlite"
    return read_status(record)["counts"]["acknowledged"] if record.exists() else 0


def _stop(proc: subprocess.Popen) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    return proc.wait(60)


def test_the_daemon_hands_every_program_to_the_machine_once_also_after_an_outage(tmp_path):
    url = f"opc.tcp://127.0.0.1:{_free_port()}"
    cell = tmp_path / "cell"
    create_cell(
        cell,
        PAPER,
        parts_per_run=1,
        name="ua",
        overrides={
            "recording": {"enabled": False},
            "opcua": {"endpoint": url, "retry_max_s": 1.0},  # catch up within a second
        },
    )
    machine = cell / "machine"
    provision_pair(
        cell / "opcua", machine, cell / "opcua" / "credentials.toml", machine / "users.toml"
    )
    daemon = _hw("watch", str(cell), log=tmp_path / "watch.log")
    serve = None
    try:
        # 1. the virtual cell is the machine: 2 runs bent with the programs it was sent
        bent = subprocess.run(
            [PY, "-m", "hairpin_watch", "cell", str(cell), "--opcua", url, "--runs", "2"]
            + ["--timeout", "90"],
            capture_output=True,
            text=True,
            cwd=REPO,
            timeout=300,
        )
        assert bent.returncode == 0, bent.stdout + bent.stderr
        assert "machine serving" in bent.stdout
        truth = read_truth(cell)
        jobs = {j.run: j for j in JobBook(machine / "jobs.sqlite").jobs()}
        for record in truth:
            assert record["bend_deg"] == [
                op["bend_deg"] for op in jobs[record["run"]].program()["operations"]
            ]
        # 2. the machine is down; the cell bends on from params/next.json (runs 2 and 3: programs
        # 3 and 4), once the daemon has made program 2 of the last part the machine cell bent
        _wait(lambda: (cell / "params" / "run-000002.json").exists(), 60, "program 2")
        folder = subprocess.run(
            [PY, "-m", "hairpin_watch", "cell", str(cell), "--runs", "2", "--timeout", "90"],
            capture_output=True,
            text=True,
            cwd=REPO,
            timeout=300,
        )
        assert folder.returncode == 0, folder.stdout + folder.stderr
        _wait(lambda: (cell / "params" / "run-000004.json").exists(), 60, "program 4")
        status = cell_status(cell)["opcua"]
        assert status["endpoint"] == url and status["counts"]["queued"] >= 2
        assert "connection refused" in status["waiting"]["error"]
        # 3. a machine back on the same job store gets what it lacked, once each
        serve = _hw(
            "opcua",
            "serve",
            str(machine),
            url,
            "--users",
            str(machine / "users.toml"),
            "--store",
            str(machine / "jobs.sqlite"),
            log=tmp_path / "serve.log",
        )
        _wait(lambda: _acknowledged(cell) == 5, 90, "5 programs acknowledged")
    finally:
        if serve is not None:
            _stop(serve)
        assert _stop(daemon) == 0
    files = sorted((cell / "params").glob("run-*.json"))
    jobs_now = JobBook(machine / "jobs.sqlite").jobs()
    assert [j.run for j in jobs_now] == list(range(5))  # each once, in run order
    for job, path in zip(jobs_now, files):
        assert job.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
        assert job.part == "paper-3x60"
    log = (cell / "hairpin-watch.log").read_text()
    assert "it had it already" not in log  # no program was sent twice
    assert "OPC UA hand-off unreachable" in log
    final = cell_status(cell)["opcua"]
    assert final["counts"] == {"queued": 0, "acknowledged": 5, "refused": 0}
    assert final["waiting"] is None
    assert json.loads(files[-1].read_text())["run"] == 4


def test_a_cell_whose_opcua_set_up_is_missing_is_refused_at_start_with_one_line(tmp_path):
    cell = tmp_path / "cell"
    create_cell(
        cell,
        PAPER,
        parts_per_run=1,
        name="ua",
        overrides={
            "recording": {"enabled": False},
            "opcua": {"endpoint": "opc.tcp://127.0.0.1:4840"},
        },
    )
    done = subprocess.run(
        [PY, "-m", "hairpin_watch", "watch", str(cell), "--once"],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=120,
    )
    assert done.returncode == 2
    lines = [line for line in done.stderr.splitlines() if "error" in line]
    assert len(lines) == 1 and "Traceback" not in done.stderr
    assert not (cell / "params" / "run-000000.json").exists()


def test_the_hand_offs_back_off_is_set_in_cell_toml_and_a_wrong_one_refused(tmp_path):
    import pytest

    from hairpin_watch.config import load_config
    from hairpin_watch.errors import UserError
    from hairpin_watch.outlet import Outlet

    cell = tmp_path / "cell"
    opcua = {"endpoint": "opc.tcp://127.0.0.1:4840", "retry_initial_s": 0.2, "retry_max_s": 3}
    create_cell(cell, PAPER, parts_per_run=1, name="ua", overrides={"opcua": opcua})
    handoff = Outlet(load_config(cell)).handoff
    assert (handoff.retry_initial_s, handoff.retry_max_s) == (0.2, 3.0)
    toml = cell / "cell.toml"
    toml.write_text(toml.read_text().replace("retry_initial_s = 0.2", "retry_initial_s = 5.0"))
    with pytest.raises(UserError, match="retry_initial_s must be positive and at most"):
        load_config(cell)


def test_a_cell_that_turns_the_hand_off_on_offers_its_newest_program_not_its_history(tmp_path):
    import shutil

    from hairpin_watch.daemon import Daemon
    from hairpin_watch.demo_cells import enable_opcua
    from hairpin_watch.opcua_handoff import HandoffRecord

    cell = tmp_path / "old-cell"  # runs 0 and 1, made before the hand-off existed
    shutil.copytree(REPO / "tests" / "hairpin_watch" / "data" / "journal-v1-cell", cell)
    for folder in ("inbox", "archive", "rejected", "recordings"):
        (cell / folder).mkdir()
    enable_opcua(cell)  # no machine listens there: the offer stays queued
    with Daemon(cell):
        pass
    record = HandoffRecord(cell / "opcua" / "handoff.sqlite", readonly=True)
    try:
        assert [(r["part"], r["run"], r["state"]) for r in record.rows()] == [
            ("paper-3x60", 1, "queued")
        ]
    finally:
        record.close()
