"""geometry.smoothing.savgol against scipy.signal.savgol_filter (mode "interp"), the filter it
replaces, on the centerline of a realistic scan (plant_fmu.scanning, the 3-D part) and on its
bend angle's course, with the windows and orders the geometry model uses."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.signal import savgol_filter

from geometry import accuracy, scanner
from geometry.analyze import analyze_file
from geometry.smoothing import savgol


@pytest.fixture(scope="module")
def centerline_mm(tmp_path_factory) -> np.ndarray:
    from plant_fmu import scanning

    els = accuracy.CASES["spatial_4bend"][0]
    wire = {"width_mm": 4.5, "height_mm": 2.36, "edge_radius_mm": 0.7, "coating_mm": 0.1}
    result, _ = scanning.scan_result(els, wire, seed=3, name="realistic")
    path = scanner.write_scan(result, tmp_path_factory.mktemp("smooth") / "part.stl")
    return np.asarray(analyze_file(path, wire=wire).centerline_mm)


@pytest.mark.parametrize("window", [5, 7, 9, 17, 41])
@pytest.mark.parametrize("order", [2, 3])
@pytest.mark.parametrize("deriv", [0, 1, 2])
def test_savgol_is_scipys_filter_on_a_scans_centerline(centerline_mm, window, order, deriv):
    spacing_mm = float(np.median(np.linalg.norm(np.diff(centerline_mm, axis=0), axis=1)))
    ours = savgol(centerline_mm, window, order, deriv=deriv, delta=spacing_mm)
    theirs = savgol_filter(
        centerline_mm, window, order, deriv=deriv, delta=spacing_mm, axis=0, mode="interp"
    )
    assert ours.shape == theirs.shape
    assert np.array_equal(ours, theirs)  # bit for bit: see geometry.smoothing


def test_savgol_on_one_dimension_and_at_the_smallest_window(centerline_mm):
    angle_deg = np.degrees(np.arctan2(centerline_mm[:, 1], centerline_mm[:, 0]))
    for n in (5, 6, 40):
        x = angle_deg[:n]
        got = savgol(x, 5, 2, deriv=1, delta=0.25)
        assert np.array_equal(got, savgol_filter(x, 5, 2, deriv=1, delta=0.25))


@pytest.mark.parametrize("window, order, n", [(4, 2, 10), (5, 5, 10), (7, 3, 6)])
def test_savgol_refuses_a_window_it_cannot_fit(window, order, n):
    with pytest.raises(ValueError, match="savgol: window"):
        savgol(np.zeros((n, 3)), window, order)


def test_the_geometry_model_does_without_scipy_signal():
    """Its import cost 0.75 to 1.1 s a process (every analyze, every daemon start)."""
    code = "import sys, geometry.analyze; print('scipy.signal' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False"
