"""The loop on the 3-D sample part (bends in height and width direction, radii 2..8 mm) in the
realistic world: a real daemon process and a real virtual-cell process, three runs of six parts,
scored on what the FMU bent. Beside the world's own misloads, one more misload and one bad scan
at fixed parts (a width bend, a height bend), and what each cost against the same part made
right: issue 10's bounds under the realistic scanner (the cell's default), where the 3-D part's
angles read up to 0.034 deg off scan to scan."""

from __future__ import annotations

import json

import numpy as np
from maderight import event_lines, moves

from hairpin_watch import demo
from hairpin_watch.design import load_design
from plant_fmu.world import WORLDS_DIR

RUNS = 3
SEED = 3
MISLOAD = (1, 2, 1)  # run, part, bend (a width bend)
BAD_SCAN = (2, 3, 2)  # (a height bend)


def test_spatial_part_converges_in_the_realistic_world(tmp_path):
    world = tmp_path / "world.toml"
    world.write_text(
        (WORLDS_DIR / "realistic.toml").read_text()
        + event_lines([("misload", *MISLOAD, 0.8), ("bad-scan", *BAD_SCAN, 3.0)])
    )
    design = demo.make_design(
        demo.REPO_SAMPLES / "spatial_4bend.json", None, tmp_path / "design.json"
    )
    result = demo.run_wire(
        tmp_path,
        "spatial",
        design,
        runs=RUNS,
        parts_per_run=6,
        batch_changes=[],
        seed=SEED,
        progress=lambda line: None,
        run_timeout_s=200.0,
        world=str(world),
    )
    measured = np.array([result.measured_deviation_deg[r] for r in range(RUNS)])
    truth = np.array([result.truth[r].mean_deviation_deg for r in range(RUNS)])
    assert measured.shape == (RUNS, 4)
    # run 0: the machine's error, larger on the width bends (their moment is larger)
    assert np.all(truth[0] < -0.5) and truth[0][1] < truth[0][0] - 0.5
    # the daemon measures what the FMU bent (both means leave the misloaded parts out)
    assert sum(result.truth[r].misloads for r in range(RUNS)) >= 2  # the world's and ours
    assert np.max(np.abs(measured - truth)) < 0.03
    for run in range(1, RUNS):
        assert np.max(np.abs(truth[run])) <= 0.07, run
    # part by part: what is out of tolerance is a misload or a near miss of the scatter
    from plant_fmu.truth import read_truth

    records = read_truth(result.cell_dir)
    for record in records:
        worst = np.max(np.abs(record["deviation_deg"]))
        if record["run"] >= 1 and any(record["misload_deg"]):
            assert worst > 0.5
        elif record["run"] >= 1:
            assert worst <= 0.15, record["file"]
    assert [
        r["scan_error_deg"][BAD_SCAN[2]] for r in records if (r["run"], r["part"]) == BAD_SCAN[:2]
    ] == [3.0]
    # a scan the daemon cannot read is answered by one more part (issue 9's "never rejected":
    # short for the 3-D part under the realistic scanner), at most one in these runs
    rejected = sorted((result.cell_dir / "rejected").glob("*.error.json"))
    assert len(rejected) <= 1, [p.name for p in rejected]
    # each scan (realistic scanner, the cell's default) within issue 9's bound on a bend angle
    # (what the scanned part showed: the bad scan's 3 deg included)
    err = result.scan_error_deg
    assert err.shape == (RUNS * 6, 4) and np.abs(err).max() < 0.05
    # issue 10: against the same part made right, a misload moves no die angle by more than
    # 0.02 deg, a bad scan by more than 0.01 (the event's bend left out, its other bends count)
    name = load_design(result.cell_dir / "design.json").name
    for (run, part, bend), bound in ((MISLOAD, 0.02), (BAD_SCAN, 0.01)):
        program = json.loads(demo.program_path(result.cell_dir, run + 1).read_text())
        scan = {s["name"]: s for s in program["scans"]}[f"{name}_run-{run}_{part}.stl"]
        assert scan["left_out"] and f"BOP {bend + 1} is" in scan["reason"], scan
        _, against_right = moves(result.cell_dir, world, SEED, run, part)
        assert against_right <= bound, ((run, part), against_right)
