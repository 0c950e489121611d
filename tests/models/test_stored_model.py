"""The committed DoE data and model: same FMU sources, reproducible data, the MAE bound."""

from __future__ import annotations

import json

import numpy as np
import pytest

from models import doe
from models.runtime import DEFAULT_ONNX, Metamodel

DATA = DEFAULT_ONNX.parent / "data"
CARD = DEFAULT_ONNX.with_suffix(".json")
MAE_BOUND_DEG = 0.03


@pytest.fixture(scope="module")
def stored():
    return {name: doe.read_csv(DATA / f"{name}.csv") for name in ("train", "test")}


def test_stored_data_come_from_the_current_fmu_sources(stored):
    from plant_fmu.build import source_hash

    current = source_hash()
    for name, (_, _, meta) in stored.items():
        assert meta["fmu_source_hash"] == current, (
            f"{name}.csv was made by another plant version: run `hairpin-watch train`"
        )
    assert json.loads(CARD.read_text())["data"]["fmu_source_hash"] == current


def test_the_doe_on_a_dask_scheduler_remakes_the_stored_files_byte_for_byte(tmp_path, fmu_path):
    """The whole DoE through the executor, on a scheduler reached by its address (as
    ``train --scheduler`` does), comes out as the shipped files, byte for byte."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster:
        files = doe.generate(
            tmp_path,
            fmu_path=fmu_path,
            scheduler=cluster.scheduler_address,
            store_dir=tmp_path / "doe",
            log=lambda _: None,
        )
    for name in ("train", "test"):
        assert files[name]["sha256"] == doe.file_sha256(DATA / f"{name}.csv")
    # 864 rows of 80 us: 70 ms of work, one task (models.executor.task_rows)
    assert len(list((tmp_path / "doe").glob("fmu-train-*/batches/b*.npy"))) == 1


def test_card_names_the_stored_files():
    card = json.loads(CARD.read_text())
    assert card["data"]["process"] == "fmu"
    for name in ("train", "test"):
        assert card["data"][name]["sha256"] == doe.file_sha256(DATA / f"{name}.csv")
    assert card["data"]["train"]["runs"] == doe.N_TRAIN
    assert card["data"]["test"]["runs"] == doe.N_TEST
    assert card["quick"] is False
    # the card says what its MAE is: agreement with the ideal FMU, not with a machine
    from models.export import METRICS_NOTE

    assert card["metrics_note"] == METRICS_NOTE and "not accuracy against" in METRICS_NOTE


def test_stored_springbacks_are_the_fmus(stored, fmu_path):
    """Re-run some stored rows on the FMU: the data set is the plant's, not a stand-in's."""
    from plant_fmu.driver import Bender

    x, y, _ = stored["test"]
    rows = np.arange(0, len(x), 9)
    with Bender(fmu_path) as bender:
        again = bender.springback_deg(x[rows])
    np.testing.assert_allclose(again, y[rows], rtol=1e-7, atol=1e-8)


def test_committed_model_meets_the_mae_bound_on_the_stored_test_set(stored):
    x, y, _ = stored["test"]
    mm = Metamodel.load()
    pred = mm.predict(x)
    mae = np.mean(np.abs(pred - y))
    assert mae < MAE_BOUND_DEG
    card = json.loads(CARD.read_text())
    assert card["metrics"]["test"]["ann"]["mae_deg"] == pytest.approx(mae, rel=1e-3, abs=1e-6)
    # the ANN beats its linear reference, whose coefficients in the card reproduce its MAE
    lin = card["linear_reference"]
    lin_pred = lin["intercept"] + x @ np.array(lin["coefficients"])
    assert np.mean(np.abs(lin_pred - y)) == pytest.approx(
        card["metrics"]["test"]["linear"]["mae_deg"]
    )
    assert mae < 0.5 * card["metrics"]["test"]["linear"]["mae_deg"]
