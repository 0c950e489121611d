"""The machine model's pure parts and its file: the section moment against the closed form of a
sharp rectangle, the regression against rows made from known weights, the prior, forgetting,
merging, the file written atomically and refreshed from a real journal."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hwkit import PAPER

from hairpin_watch import machine_model as mm
from hairpin_watch.design import load_design
from hairpin_watch.journal import Journal

WIRE = {"width_mm": 4.5, "height_mm": 2.36, "edge_radius_mm": 0.7}
MATERIAL = {"swift_k_mpa": 441.0, "swift_eps0": 0.002, "swift_n": 0.33}


def test_moment_of_a_sharp_rectangle_is_the_closed_form():
    # eps0 = 0, no edge radius: M = 2 K b (t/2)^(n+2) / ((n+2) rho^n), rho = R + t/2
    wire = {**WIRE, "edge_radius_mm": 0.0}
    material = {**MATERIAL, "swift_eps0": 0.0}
    radius = np.array([2.0, 4.0, 8.0])
    got = mm.section_moment_nm(["h", "h", "w"], radius, wire, material)
    n, k = 0.33, 441.0
    for value, r, (b, t) in zip(got, radius, [(4.5, 2.36), (4.5, 2.36), (2.36, 4.5)]):
        rho = r + t / 2
        expected = 2 * k * b * (t / 2) ** (n + 2) / ((n + 2) * rho**n) * 1e-3
        assert value == pytest.approx(expected, rel=2e-3)


def test_moment_grows_with_flow_stress_and_the_width_axis_and_falls_with_the_radius():
    m = mm.section_moment_nm(["h", "h", "w"], np.array([4.0, 8.0, 4.0]), WIRE, MATERIAL)
    assert m[1] < m[0] < m[2]
    stronger = mm.section_moment_nm(["h"], np.array([4.0]), WIRE, {**MATERIAL, "swift_k_mpa": 500})
    assert stronger[0] == pytest.approx(m[0] * 500 / 441, rel=1e-6)


def _rows(weights: np.ndarray, n_runs: int, rng: np.random.Generator, noise: float) -> list:
    """Rows of runs at varied dies and angles whose offset is features @ weights + noise."""
    rows = []
    for seq in range(n_runs):
        axis = ["h", "w", "h"]
        radius = rng.choice([2.0, 4.0, 6.0, 8.0], 3)
        u = rng.uniform(20, 85, 3)
        sb = 0.018 * u * (1 + radius / 8)
        moment = mm.section_moment_nm(axis, radius, WIRE, MATERIAL)
        x = mm.feature_matrix(moment, u, sb, np.full(3, seq))
        z = x @ weights + rng.normal(0, noise, 3)
        for k in range(3):
            rows.append(
                {
                    "key": f"p/{seq}",
                    "seq": seq,
                    "axis": axis[k],
                    "moment_nm": moment[k],
                    "bend_deg": u[k],
                    "springback_deg": sb[k],
                    "offset_deg": z[k],
                    "stderr_deg": noise,
                }
            )
    return rows


def test_fit_recovers_known_weights_and_predicts_within_its_sd():
    rng = np.random.default_rng(3)
    weights = np.array([-0.15, -0.35, -0.02, -0.15, -0.12, -0.005])
    rows = _rows(weights, 40, rng, noise=0.01)
    model = mm.fit(rows)
    assert model.runs == 40 and model.rows == 120 and model.next_run == 40
    check = _rows(weights, 5, np.random.default_rng(4), noise=0.0)
    x = mm.feature_matrix(*(np.array([r[k] for r in check]) for k in
                            ("moment_nm", "bend_deg", "springback_deg", "seq")))  # fmt: skip
    z, sd = model.predict(x)
    truth = np.array([r["offset_deg"] for r in check])
    assert np.max(np.abs(z - truth)) < 0.03
    assert np.all(np.abs(z - truth) < 3 * sd)


def test_no_rows_is_the_prior_centred_on_zero():
    model = mm.fit([])
    x = mm.feature_matrix(np.array([1.4]), np.array([60.0]), np.array([1.1]), np.array([0]))
    z, sd = model.predict(x)
    assert z[0] == 0.0
    expected = np.sqrt(np.sum((mm.PRIOR_SD * x[0]) ** 2) + mm.MODEL_SD_DEG**2)
    assert sd[0] == pytest.approx(expected)


def test_one_die_and_angle_fixes_the_prediction_there_not_elsewhere():
    rng = np.random.default_rng(5)
    rows = []
    for seq in range(3):
        for _bend in range(3):
            rows.append({"key": f"a/{seq}", "seq": seq, "axis": "h", "moment_nm": 1.35,
                         "bend_deg": 61.0, "springback_deg": 1.19, "stderr_deg": 0.01,
                         "offset_deg": -1.0 + rng.normal(0, 0.01)})  # fmt: skip
    model = mm.fit(rows)
    seen = mm.feature_matrix(np.array([1.35]), np.array([61.0]), np.array([1.19]), np.array([3]))
    other = mm.feature_matrix(np.array([3.0]), np.array([30.0]), np.array([2.0]), np.array([3]))
    z, sd = model.predict(np.vstack([seen, other]))
    assert z[0] == pytest.approx(-1.0, abs=0.03)
    assert sd[0] < 0.05 < 3 * sd[0] < sd[1]


def test_old_runs_are_forgotten_with_the_half_life():
    old = [
        {
            "key": f"a/{s}",
            "seq": s,
            "axis": "h",
            "moment_nm": 1.35,
            "bend_deg": 61.0,
            "springback_deg": 1.19,
            "stderr_deg": 0.01,
            "offset_deg": -1.0,
        }
        for s in range(5)
    ]
    new = [{**r, "key": f"b/{r['seq']}", "seq": r["seq"] + 200, "offset_deg": -0.5} for r in old]
    model = mm.fit(old + new)  # fmt: skip
    x = mm.feature_matrix(np.array([1.35]), np.array([61.0]), np.array([1.19]), np.array([205]))
    assert model.predict(x)[0][0] == pytest.approx(-0.5, abs=0.05)


def test_merge_adds_new_runs_once_in_order_and_keeps_the_newest():
    stored = [{"key": "a/0", "seq": 0}]
    made = []

    def run(key):
        return key, lambda seq: made.append(key) or [{"key": key, "seq": seq}]

    rows = mm.merge(stored, [run("a/0"), run("a/1"), run("b/0")])
    assert [(r["key"], r["seq"]) for r in rows] == [("a/0", 0), ("a/1", 1), ("b/0", 2)]
    assert made == ["a/1", "b/0"]
    many = mm.merge([], [run(f"c/{i}") for i in range(mm.MAX_RUNS_KEPT + 5)])
    assert len(many) == mm.MAX_RUNS_KEPT and many[0]["key"] == "c/5"


def test_die_changes():
    design = load_design(PAPER)
    ops = [{"axis": "h", "die_radius_mm": 4.0}, {"axis": "h", "die_radius_mm": 6.0},
           {"axis": "w", "die_radius_mm": 4.0}]  # fmt: skip
    assert mm.die_changes(ops, design.bends).tolist() == [False, True, True]


def _program(run: int, created: str, bend_deg: list[float]) -> dict:
    return {
        "part": "paper-3x60",
        "run": run,
        "created": created,
        "wire": {**WIRE, "coating_mm": 0.1},
        "material": {**MATERIAL, "youngs_modulus_gpa": 88.0},
        "operations": [{"axis": "h", "die_radius_mm": 4.0, "bend_deg": u} for u in bend_deg],
    }


def test_refresh_from_a_journal_writes_the_file_once_per_new_run(tmp_path):
    def springback(axis, radius, u, wire, material):
        return 0.02 * np.asarray(u) * (1 + np.asarray(radius) / 8)

    with Journal(tmp_path / "journal.sqlite") as journal:
        for run in range(3):
            doc = _program(run, f"2026-12-15T10:0{run}:00.000Z", [61.0, 61.5, 62.0])
            journal.add_run(run, state={}, program=doc, created_at=doc["created"])
        measured = [59.0, 59.5, None]
        journal.close_run(0, {"measured_deg": measured, "stderr_deg": [0.01, 0.01, None]})
        journal.close_run(1, {"die_change": [1], "scans": [], "events": []})  # no mean
        path = mm.refresh(tmp_path, journal.runs(), springback)
        data = json.loads(path.read_text())
        assert data["schema"] == mm.SCHEMA and data["model"]["fitted_from_runs"] == 1
        assert [r["bend"] for r in data["rows"]] == [0, 1]  # bend 2 measured nothing
        row = data["rows"][0]
        assert row["offset_deg"] == pytest.approx(
            59.0 - (61.0 - springback("h", 4.0, 61.0, WIRE, MATERIAL))
        )
        stamp = path.stat().st_mtime_ns
        mm.refresh(tmp_path, journal.runs(), springback)
        assert path.stat().st_mtime_ns == stamp  # nothing new: not written again
        journal.close_run(2, {"measured_deg": [59.1, 59.6, 60.0], "stderr_deg": [0.01] * 3})
        mm.refresh(tmp_path, journal.runs(), springback)
    model, rows = mm.load(tmp_path)
    assert model.runs == 2 and len(rows) == 5 and {r["seq"] for r in rows} == {0, 1}
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_a_cell_with_a_machine_model_plans_run_0_and_a_die_change_with_it(tmp_path):
    """The daemon on a cell with a machine model: run 0 planned with it (program, status,
    recording); a die change in the design found at the next start: the open run closed, the
    next one planned with it on the changed bend, the others' die angles kept."""
    import subprocess
    import sys

    from hwkit import make_cell, read_series, read_texts

    from hairpin_watch.daemon import Daemon
    from hairpin_watch.process_model import load_metamodel, nominal_springback

    cell = make_cell(tmp_path, PAPER)
    spring = nominal_springback(load_metamodel())
    with Journal(tmp_path / "history.sqlite") as journal:  # another design's runs, R 4 and R 6
        for run, (radius, y) in enumerate([(4.0, 59.0), (6.0, 49.2)]):
            u = 61.0 if radius == 4.0 else 51.0
            doc = {**_program(run, f"2026-12-15T09:0{run}:00.000Z", [u] * 3), "part": "other"}
            for op in doc["operations"]:
                op["die_radius_mm"] = radius
            journal.add_run(run, state={}, program=doc, created_at=doc["created"])
            journal.close_run(run, {"measured_deg": [y] * 3, "stderr_deg": [0.01] * 3})
        mm.refresh(cell, journal.runs(), spring)
    with Daemon(cell):
        pass
    run0 = json.loads((cell / "params" / "run-000000.json").read_text())
    used = run0["machine_model"]
    assert used["bends"] == [0, 1, 2] and used["fitted_from_runs"] == 2
    assert all(-1.5 < z < -0.5 for z in used["offset_deg"])  # about 59 - f(61) at R 4
    assert [c["target_deg"] for c in run0["control"]] == pytest.approx(
        [60.0 - z for z in used["offset_deg"]],
        abs=1e-4,  # offsets rounded to 1e-4
    )
    status = subprocess.run([sys.executable, "-m", "hairpin_watch", "status", str(cell)],
                            capture_output=True, text=True, check=True).stdout  # fmt: skip
    assert "machine model planned this program: BOP 1 " in status
    assert "machine model: machine-model.json fitted from 2 run(s) on h R4, h R6" in status
    series = read_series(sorted((cell / "recordings").glob("*.rrd")))
    assert [v for _, v in series["/machine_model/BOP2/offset_deg"]] == [used["offset_deg"][1]]

    design = json.loads((cell / "design.json").read_text())
    [e for e in design["elements"] if e["kind"] == "B"][1]["radius_mm"] = 6.0
    (cell / "design.json").write_text(json.dumps(design))
    with Daemon(cell) as daemon:
        run0_row = daemon.journal.run_row(0)
    assert json.loads(run0_row["closing"])["die_change"] == [1]
    run1 = json.loads((cell / "params" / "run-000001.json").read_text())
    assert run1["machine_model"]["bends"] == [1] and run1["operations"][1]["die_radius_mm"] == 6
    for k in (0, 2):
        assert run1["operations"][k]["bend_deg"] == run0["operations"][k]["bend_deg"]
    assert run1["operations"][1]["bend_deg"] != run0["operations"][1]["bend_deg"]
    texts = read_texts(sorted((cell / "recordings").glob("*.rrd")))
    assert any(t.startswith("die change on bend(s) 1: run 0 closed, run 1 from the machine model")
               for t in texts)  # fmt: skip


def test_a_part_type_of_another_conductor_is_learned_and_planned_on_its_own_wire(tmp_path):
    """A cell of two designs, the second of another conductor (3 x 1.5 mm): its runs' rows carry
    the metamodel's springback and the moment on its own wire, not the cell's [wire], and its
    run 0 is planned by the machine model on that wire. The springback is checked against the
    metamodel fed by hand (models.runtime), not through the code under test."""
    from hwkit import design_dict

    from hairpin_watch.cellfolder import add_design, create_cell
    from hairpin_watch.config import load_config
    from hairpin_watch.parts import Parts
    from hairpin_watch.process_model import load_metamodel

    thin = {"width_mm": 3.0, "height_mm": 1.5, "edge_radius_mm": 0.5, "coating_mm": 0.1}
    other = {**design_dict(PAPER), "name": "thin-3x60", "wire": thin}
    (tmp_path / "thin.json").write_text(json.dumps(other))
    cell = tmp_path / "cell"
    create_cell(cell, PAPER, name="two", overrides={"recording": {"enabled": False}})
    add_design(cell, tmp_path / "thin.json")
    metamodel = load_metamodel()
    config = load_config(cell)
    with Journal(cell / "journal.sqlite") as journal:
        parts = Parts(config, journal, metamodel=metamodel)
        proc = parts.processors["thin-3x60"]
        assert proc.wire == thin != config.wire
        doc = proc.first_program().document
        assert doc["wire"] == thin
        u = [op["bend_deg"] for op in doc["operations"]]
        journal.add_run(0, state={}, program=doc, created_at=doc["created"], design="thin-3x60")
        journal.close_run(0, {"measured_deg": [59.0] * 3, "stderr_deg": [0.01] * 3},
                          design="thin-3x60")  # fmt: skip
        mm.refresh(cell, journal.runs(), proc.springback)
        model, rows = mm.load(cell)
        # by hand: width, height, edge radius, die radius, u, E, K of the thin wire
        x = np.array([[3.0, 1.5, 0.5, 4.0, uk, 88.0, 441.0] for uk in u])
        assert [r["springback_deg"] for r in rows] == pytest.approx(metamodel.predict(x), abs=1e-5)
        on_cell_wire = np.array([[4.5, 2.36, 0.7, 4.0, uk, 88.0, 441.0] for uk in u])
        assert np.all(np.abs(metamodel.predict(on_cell_wire) - metamodel.predict(x)) > 0.05)
        moment = mm.section_moment_nm(["h"] * 3, np.full(3, 4.0), thin, config.material)
        assert [r["moment_nm"] for r in rows] == pytest.approx(moment, abs=1e-5)
        # the next run 0 of that design: the model's prediction on the thin wire's features
        again = proc.first_program().document["machine_model"]
        feats = mm.feature_matrix(moment, np.array(u), metamodel.predict(x), np.full(3, 1))
        z, _ = model.predict(feats)
        assert again["offset_deg"] == pytest.approx(z, abs=2e-4)
