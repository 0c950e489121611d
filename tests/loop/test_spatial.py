"""The loop on the 3-D sample part (bends in height and width direction, radii 2..8 mm) in the
realistic world: a real daemon process and a real virtual-cell process, three runs of six parts,
scored on what the FMU bent."""

from __future__ import annotations

import numpy as np

from hairpin_watch import demo

RUNS = 3


def test_spatial_part_converges_in_the_realistic_world(tmp_path):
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
        seed=3,
        progress=lambda line: None,
        run_timeout_s=200.0,
    )
    measured = np.array([result.measured_deviation_deg[r] for r in range(RUNS)])
    truth = np.array([result.truth[r].mean_deviation_deg for r in range(RUNS)])
    assert measured.shape == (RUNS, 4)
    # run 0: the machine's error, larger on the width bends (their moment is larger)
    assert np.all(truth[0] < -0.5) and truth[0][1] < truth[0][0] - 0.5
    # the daemon measures what the FMU bent (both means leave the misloaded parts out)
    assert sum(result.truth[r].misloads for r in range(RUNS)) >= 1  # this seed has one
    assert np.max(np.abs(measured - truth)) < 0.03
    for run in range(1, RUNS):
        assert np.max(np.abs(truth[run])) <= 0.07, run
    # part by part: what is out of tolerance is a misload or a near miss of the scatter
    from plant_fmu.truth import read_truth

    for record in read_truth(result.cell_dir):
        worst = np.max(np.abs(record["deviation_deg"]))
        if record["run"] >= 1 and any(record["misload_deg"]):
            assert worst > 0.5
        elif record["run"] >= 1:
            assert worst <= 0.15, record["file"]
    # a scan the daemon cannot read is answered by one more part; with this seed the realistic
    # scanner's run 2 part 5 reads with a 5th bend (issue 9's "never rejected": short), no more
    rejected = sorted((result.cell_dir / "rejected").glob("*.error.json"))
    assert len(rejected) <= 1, [p.name for p in rejected]
    # each scan (realistic scanner, the cell's default) within issue 9's bound on a bend angle
    err = result.scan_error_deg
    assert err.shape == (RUNS * 6, 4) and np.abs(err).max() < 0.05
