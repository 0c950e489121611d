"""The DoE executor on a real Dask LocalCluster: stored per sample, restart after a real kill -9,
one retry for failures, vectorized tasks in batches."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from models.doe_store import BATCHES
from models.executor import RESULTS, DoeError, evaluate_rows, read_results, run_doe, run_rows

REPO = Path(__file__).resolve().parents[2]

#: a task module the workers import (written to a temp folder on PYTHONPATH): it notes every
#: call in a log, so a test can count how often each sample really ran
TASK_MODULE = textwrap.dedent(
    """
    import os, time

    def slow(sample):
        fd = os.open(os.environ["DOE_CALLS"], os.O_WRONLY | os.O_APPEND | os.O_CREAT)
        os.write(fd, (sample["id"] + "\\n").encode())
        os.close(fd)
        time.sleep(sample["sleep_s"])
        if sample.get("fail"):
            raise ValueError("cannot do " + sample["id"])
        return {"y": sample["x"] ** 2}

    def square_rows():
        return lambda x: x[:, 0] ** 2 + x[:, 1]

    def slow_rows():
        # x[:, 0] is the row number; a call notes its rows; a row with x[:, 1] < 0 fails
        def sim(x):
            fd = os.open(os.environ["DOE_CALLS"], os.O_WRONLY | os.O_APPEND | os.O_CREAT)
            os.write(fd, "".join(f"r{int(v)}\\n" for v in x[:, 0]).encode())
            os.close(fd)
            time.sleep(0.02 * len(x))
            if (x[:, 1] < 0).any():
                raise ValueError("negative row")
            return x[:, 0] ** 2 + x[:, 1]
        return sim
    """
)
DRIVER = textwrap.dedent(
    """
    import sys
    from models.executor import run_doe
    from doe_tasks import slow
    if __name__ == "__main__":  # Dask's worker processes import this module again
        n, out = int(sys.argv[1]), sys.argv[2]
        samples = [{"id": f"s{i:03d}", "x": i, "sleep_s": 0.15} for i in range(n)]
        print(run_doe(slow, samples, out, workers=2, progress=False).summary(), flush=True)
    """
)
ROWS_DRIVER = textwrap.dedent(
    """
    import sys
    import numpy as np
    from models.executor import run_rows
    from doe_tasks import slow_rows
    if __name__ == "__main__":
        n, out = int(sys.argv[1]), sys.argv[2]
        x = np.column_stack([np.arange(n, dtype=float), np.ones(n)])
        y, report = run_rows(x, slow_rows, ("i", "b"), out, batch_size=8, workers=2,
                             progress=False)
        print(report.summary(), flush=True)
    """
)


@pytest.fixture
def task_env(tmp_path, monkeypatch):
    (tmp_path / "doe_tasks.py").write_text(TASK_MODULE)
    (tmp_path / "driver.py").write_text(DRIVER)
    (tmp_path / "rows_driver.py").write_text(ROWS_DRIVER)
    calls = tmp_path / "calls.log"
    path = os.pathsep.join([str(REPO), str(tmp_path), os.environ.get("PYTHONPATH", "")])
    monkeypatch.setenv("PYTHONPATH", path)
    monkeypatch.setenv("DOE_CALLS", str(calls))
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path, calls


def _calls(path: Path) -> Counter:
    return Counter(path.read_text().split()) if path.exists() else Counter()


def _result_ids(out: Path) -> list[str]:
    return [json.loads(line)["id"] for line in (out / RESULTS).read_text().splitlines()]


def kill_when(cmd: list[str], stored, *, timeout_s: float = 120) -> None:
    """Start cmd in its own process group; once ``stored()`` is true, SIGKILL the group (the
    driver and its Dask workers, no clean-up)."""
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:  # kill once a few are stored, long before the end
        if stored():
            break
        if proc.poll() is not None:
            pytest.fail(f"the DoE ended before the kill, exit code {proc.returncode}")
        time.sleep(0.05)
    else:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail(f"the DoE stored nothing within {timeout_s} s")
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


def _lines(path: Path) -> int:
    return len(path.read_bytes().splitlines()) if path.exists() else 0


def test_kill_9_then_restart_loses_no_finished_sample_and_repeats_none(task_env):
    tmp, calls = task_env
    out, n = tmp / "doe", 40
    cmd = [sys.executable, str(tmp / "driver.py"), str(n), str(out)]
    kill_when(cmd, lambda: _lines(out / RESULTS) >= 8)
    stored_before = set(read_results(out))
    assert 8 <= len(stored_before) < n
    calls_before = _calls(calls)

    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"{len(stored_before)} already stored" in done.stdout
    ids = _result_ids(out)
    assert sorted(ids) == [f"s{i:03d}" for i in range(n)]  # every sample once: none lost, no twin
    calls_after = _calls(calls)
    for sid in stored_before:  # a stored sample never runs again
        assert calls_after[sid] == calls_before[sid] == 1
    results = read_results(out)
    assert all(results[f"s{i:03d}"]["y"] == i * i for i in range(n))


def test_failed_samples_are_retried_once_and_reported_and_retried_on_restart(task_env):
    from doe_tasks import slow

    tmp, calls = task_env
    samples = [{"id": f"s{i}", "x": i, "sleep_s": 0.0, "fail": i == 2} for i in range(6)]
    report = run_doe(slow, samples, tmp / "doe", workers=1, progress=False)
    assert report.done == 5 and list(report.failed) == ["s2"]
    assert "ValueError: cannot do s2" in report.failed["s2"]
    assert _calls(calls)["s2"] == 2 and _calls(calls)["s0"] == 1
    rows = [json.loads(s) for s in (tmp / "doe" / RESULTS).read_text().splitlines()]
    assert [r["attempts"] for r in rows if r["id"] == "s2"] == [2]

    again = run_doe(slow, samples, tmp / "doe", workers=1, progress=False)
    assert again.skipped == 5 and list(again.failed) == ["s2"]
    assert _calls(calls)["s0"] == 1 and _calls(calls)["s2"] == 4


def test_a_folder_of_another_doe_is_refused_and_a_torn_line_is_cut(task_env):
    from doe_tasks import slow

    tmp, _ = task_env
    samples = [{"id": f"s{i}", "x": i, "sleep_s": 0.0} for i in range(3)]
    run_doe(slow, samples, tmp / "doe", workers=1, progress=False)
    with open(tmp / "doe" / RESULTS, "ab") as fh:
        fh.write(b'{"id": "s9", "ok": tr')  # a kill in the middle of a write
    assert set(read_results(tmp / "doe")) == {"s0", "s1", "s2"}
    report = run_doe(slow, samples, tmp / "doe", workers=1, progress=False)
    assert report.skipped == 3 and (tmp / "doe" / RESULTS).read_bytes().endswith(b"}\n")
    with pytest.raises(DoeError, match="holds another DoE"):
        run_doe(slow, samples[:2], tmp / "doe", workers=1, progress=False)
    with pytest.raises(DoeError, match="appears twice"):
        run_doe(slow, samples + samples[:1], tmp / "other", workers=1, progress=False)


def test_rows_in_batches_come_back_in_order(task_env):
    from doe_tasks import square_rows

    tmp, _ = task_env
    x = np.column_stack([np.arange(50.0), np.ones(50)])
    y = evaluate_rows(
        x, square_rows, ("a", "b"), tmp / "rows", batch_size=16, workers=2, progress=False
    )
    assert np.array_equal(y, x[:, 0] ** 2 + 1)


def test_rows_kill_9_then_restart_loses_no_stored_batch_and_repeats_none(task_env):
    tmp, calls = task_env
    out, n = tmp / "rows", 120  # 15 batches of 8 rows, 0.16 s each, on 2 workers
    cmd = [sys.executable, str(tmp / "rows_driver.py"), str(n), str(out)]
    batches = out / BATCHES
    kill_when(cmd, lambda: batches.exists() and len(list(batches.glob("b*.npy"))) >= 3)
    before = {p.name: p.read_bytes() for p in batches.glob("b*.npy")}
    assert 3 <= len(before) < 15
    stored_rows = {f"r{8 * int(name[1:7]) + i}" for name in before for i in range(8)}
    calls_before = _calls(calls)

    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"{8 * len(before)} already stored, {n - 8 * len(before)} run" in done.stdout
    for name, data in before.items():  # a stored batch is not written again
        assert (batches / name).read_bytes() == data
    calls_after = _calls(calls)
    for row in stored_rows:  # nor run again
        assert calls_after[row] == calls_before[row] == 1
    assert set(calls_after) == {f"r{i}" for i in range(n)}
    x = np.column_stack([np.arange(n, dtype=float), np.ones(n)])
    y, report = run_rows(x, "unused", ("i", "b"), out, batch_size=8, progress=False)
    assert report.skipped == n and np.array_equal(y, x[:, 0] ** 2 + 1)


def test_failed_rows_are_retried_once_reported_and_the_good_ones_kept(task_env):
    from doe_tasks import slow_rows

    tmp, calls = task_env
    x = np.column_stack([np.arange(10.0), np.ones(10)])
    x[3, 1] = -1.0
    y, report = run_rows(
        x, slow_rows, ("i", "b"), tmp / "rows", batch_size=5, workers=1, progress=False
    )
    assert report.done == 9 and list(report.failed) == ["row 3"]
    assert "ValueError: negative row" in report.failed["row 3"]
    assert np.isnan(y[3]) and np.array_equal(np.delete(y, 3), np.delete(x[:, 0] ** 2 + 1, 3))
    # batch 0 whole, then its rows one by one, then row 3 again alone: two tries of row 3
    assert _calls(calls)["r3"] == 3 and _calls(calls)["r0"] == 2 and _calls(calls)["r7"] == 1
    with pytest.raises(DoeError, match="1 DoE rows failed, first row 3: ValueError"):
        evaluate_rows(
            x, slow_rows, ("i", "b"), tmp / "rows", batch_size=5, workers=1, progress=False
        )
    assert _calls(calls)["r3"] == 5 and _calls(calls)["r0"] == 2  # a restart tries failures only
    with pytest.raises(DoeError, match="holds another DoE"):
        run_rows(x[:9], slow_rows, ("i", "b"), tmp / "rows", batch_size=5, progress=False)


@pytest.mark.timeout(60)
def test_rows_on_a_client_that_is_not_the_default_one_complete(task_env):
    """Two clusters in one process (as benchmarks/executor.py runs): a DoE on the older client
    must track its futures on that client's loop, not the default client's (there it hung in
    about every second run)."""
    from doe_tasks import square_rows

    from models.executor import connect

    tmp, _ = task_env
    x = np.column_stack([np.arange(64.0), np.ones(64)])
    with connect(workers=1) as first, connect(workers=1):
        for k in range(4):
            y = evaluate_rows(
                x,
                square_rows,
                ("a", "b"),
                tmp / f"r{k}",
                batch_size=1,
                client=first,
                progress=False,
            )
            assert np.array_equal(y, x[:, 0] ** 2 + 1)


def test_the_default_task_size_follows_the_row_cost_and_the_table_not_the_workers(tmp_path):
    from models.executor import TASK_MAX_S, TASK_MIN_S, task_rows

    cost = 8e-5  # an FMU row
    assert task_rows(864, cost) == 864  # the whole DoE is 70 ms: one task
    big = task_rows(20_000, cost)
    assert TASK_MIN_S <= big * cost < TASK_MIN_S + cost and 20_000 / big >= 4
    huge = task_rows(10_000_000, cost)
    assert TASK_MAX_S <= huge * cost < TASK_MAX_S + cost  # a kill loses at most ~2 s a worker
    assert task_rows(100_000, cost) == 12_500  # in between: 8 tasks
    assert task_rows(1000, None) == 256 and task_rows(10, None) == 10
    # run_rows takes it from the factory's row_cost_s: the store's batches say so

    class Rows:
        row_cost_s = 0.01  # a row of 10 ms: 40 rows a task (TASK_MIN_S)

        def __call__(self):
            return lambda x: x[:, 0] + 1

    x = np.column_stack([np.arange(120.0), np.zeros(120)])
    y, report = run_rows(x, Rows(), ("i", "b"), tmp_path / "rows", workers=1, progress=False)
    assert np.array_equal(y, x[:, 0] + 1) and report.done == 120
    info = json.loads((tmp_path / "rows" / "rows.json").read_text())
    assert info["batch_size"] == 40 and len(list((tmp_path / "rows" / BATCHES).iterdir())) == 3


def test_a_local_cluster_opens_no_dashboard_and_leaves_port_8787_alone():
    import warnings

    from models.executor import connect

    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # "Port 8787 is already in use" is one
        with connect(workers=1) as client:
            services = client.scheduler_info()["services"]
            assert client.submit(abs, -3).result() == 3
    # what the scheduler listens on besides its own port: one HTTP server, not on 8787
    assert 8787 not in services.values()
