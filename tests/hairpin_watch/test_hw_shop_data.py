"""``train --from-journal``: a cell's closed runs as training rows (the measured springback at the
known inputs), folded into a quick training with a weight and recorded in the model card."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hwkit import PAPER, make_cell

from hairpin_watch.config import load_config
from hairpin_watch.design import load_design
from hairpin_watch.journal import Journal
from hairpin_watch.processor import ScanProcessor
from hairpin_watch.shop_data import from_journals
from models.runtime import Metamodel, metamodel_inputs

LOSS_DEG = [1.0, 0.9, 1.1]  # the stand-in machine's arc lost per bend, deg


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    """A cell whose journal holds run 0 (closed, measured LOSS_DEG short of the metamodel) and
    run 1 (open)."""
    return closed_cell(tmp_path_factory.mktemp("shop"), LOSS_DEG)


def closed_cell(root, loss_deg):
    """A cell whose run 0 is closed, measured ``loss_deg`` (per bend) short of the metamodel;
    (cell, die angles u, measured angles)."""
    cell_dir = make_cell(root, PAPER)
    config = load_config(cell_dir)
    design = load_design(config.design_path)
    with Journal(config.journal_path) as journal:
        processor = ScanProcessor(config, design, journal)
        first = processor.first_program()
        journal.add_run(0, state=first.state, program=first.document, created_at=first.created)
        u = np.array([op["bend_deg"] for op in first.document["operations"]])
        measured = (
            u
            - processor.model.metamodel.predict(
                np.array(
                    [
                        metamodel_inputs(b, design.wire, design.material, v)
                        for b, v in zip(design.bends, u)
                    ]
                )  # fmt: skip
            )
            - np.array(loss_deg)
        )
        journal.close_run(0, {"measured_deg": measured.tolist(), "stderr_deg": [0.01] * 3})
        journal.add_run(1, state=first.state, program={**first.document, "run": 1},
                        created_at=first.created)  # fmt: skip
    return cell_dir, u, measured


def test_rows_are_the_measured_springback_at_the_nominal_inputs(cell):
    cell_dir, u, measured = cell
    mm = Metamodel.load()
    shop = from_journals([cell_dir], weight=3, metamodel=mm)
    assert shop["x"].shape == (3, 7) and shop["weight"] == 3
    np.testing.assert_allclose(shop["springback"], u - measured)
    np.testing.assert_allclose(shop["springback"] - mm.predict(shop["x"]), LOSS_DEG, atol=1e-9)
    record = shop["record"]
    assert record["runs"] == 1 and record["rows"] == 3 and record["weight"] == 3
    assert record["cells"][0]["name"] == load_config(cell_dir).name


def test_a_bend_measured_beyond_its_die_angle_is_left_out_and_counted(tmp_path):
    """No springback (a bad scan's +3 deg, a bend the machine over-bent) is nothing the
    metamodel can learn: its training takes the log of the springback over the angle, and such a
    row ended `train --from-journal` in a traceback (ValueError: log_ratio needs positive
    springbacks)."""
    cell_dir, u, measured = closed_cell(tmp_path, [1.0, -3.0, 1.1])
    assert measured[1] > u[1]
    shop = from_journals([cell_dir], weight=1, metamodel=Metamodel.load())
    np.testing.assert_allclose(shop["springback"], (u - measured)[[0, 2]])
    assert shop["record"]["rows"] == 2 and shop["record"]["left_out_no_springback"] == 1


def test_folded_into_training_and_recorded_in_the_card(cell, tmp_path, fmu_path):
    from models import pipeline

    cell_dir, _, _ = cell
    shop = from_journals([cell_dir], weight=4, metamodel=Metamodel.load())
    out = tmp_path / "model"  # never the shipped models/springback.onnx
    card = pipeline.regenerate(out, quick=True, epochs=2, progress=False, fmu_path=fmu_path,
                               shop=shop, log=lambda _: None)  # fmt: skip
    training = card["training"]
    assert training["n_fit"] + training["n_val"] == pipeline.QUICK["n_train"] + 4 * 3
    assert card["shop_data"]["runs"] == 1 and card["shop_data"]["weight"] == 4
    assert card["shop_data"]["cells"][0]["runs"] == 1


def test_a_folder_that_is_no_cell_is_one_line(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "hairpin_watch",
            "train",
            "--quick",
            "--out",
            str(tmp_path / "m"),
            "--from-journal",
            str(tmp_path),
        ],  # fmt: skip
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2, proc.stderr
    assert "no cell folder" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "m" / "springback.onnx").exists()
