"""A bend's angle_se_deg says what the scan pins of its angle (issue 9): the 3-D part's 20 mm
straights leave each angle a standard error of 0.004 to 0.01 deg on the realistic scanner, and
a reading that far off is within a few of it.

Truth: the design the realistic profile (plant_fmu.scanning: sweep of the FE keystone section,
ray-cast views, seams, spikes, noise) swept the part from; never the section fit.
"""

from __future__ import annotations

import math

from geometry import accuracy, scanner
from geometry.analyze import analyze_file
from geometry.elements import bends, reverse_elements
from plant_fmu import scanning

WIRE = {"width_mm": 5.0, "height_mm": 2.0, "edge_radius_mm": 0.6, "coating_mm": 0.1}


def test_a_3d_parts_angle_off_by_its_noise_is_within_three_of_its_standard_errors(tmp_path):
    """Seed 411 on the 5.00 x 2.00 wire: bend 2 (75 deg, R 2) reads 0.026 deg off, the noise
    of its two 20 mm straights (without the scan's noise 0.005 deg): its angle_se_deg is
    0.009; every bend within three of its own, each between 0.003 and 0.015 deg."""
    design, _ = accuracy.CASES["spatial_4bend"]
    result, _ = scanning.scan_result(design, WIRE, seed=411, name="realistic")
    a = analyze_file(scanner.write_scan(result, tmp_path / "part.stl"), wire=WIRE)
    got = bends(a.elements)
    truth = bends(design)
    if abs(got[0]["angle_deg"] - truth[0]["angle_deg"]) > 1.0:  # read from the other end
        truth = bends(reverse_elements(design))
    errors = [abs(m["angle_deg"] - t["angle_deg"]) for m, t in zip(got, truth)]
    assert max(errors) > 0.02  # over the 0.01 deg aim: what the test is about
    for m, err in zip(got, errors):
        se = m["angle_se_deg"]
        assert se is not None and math.isfinite(se)
        assert 0.003 < se < 0.015, m
        assert err < 3.0 * se, (err, se)
