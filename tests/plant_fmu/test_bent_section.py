"""The virtual cell's scanner: the plant's section relation is the FE fit of models/fe, and the
realistic profile's scans show what it says (a keystone, one side unseen) while the ideal one
shows the nominal section all round.

Truth: models.fe.keystone (fitted to CalculiX points) for the relation; the bent elements the
scans were swept from for the angles.
"""

from __future__ import annotations

import numpy as np
import pytest

from geometry.analyze import analyze_file
from models.fe import keystone as fe_keystone
from plant_fmu import bent_section, scanning, variables
from plant_fmu.errors import PlantError


def test_the_relation_is_the_fe_fit():
    assert bent_section.KEYSTONE_EXPONENT == fe_keystone.KEYSTONE_EXPONENT
    assert bent_section.MEAN_WIDTH == fe_keystone.MEAN_WIDTH
    assert bent_section.EXTENT_CHANGE == fe_keystone.EXTENT_CHANGE
    for across, extent, r in ((4.5, 2.36, 0.7), (2.36, 4.5, 0.7), (3.0, 1.5, 0.4), (1.6, 5.0, 0.5)):
        for die in (2.0, 4.0, 8.0):
            fe = fe_keystone.section_after_bend(
                np.array([across]), np.array([extent]), np.array([r]), np.array([die]), 0.1
            )
            got = bent_section.bent_section(across, extent, r, die, 0.1)
            assert got["keystone_ratio"] == pytest.approx(fe["keystone_ratio"][0], rel=1e-12)
            mean = np.sqrt(fe["inner_width_mm"][0] * fe["outer_width_mm"][0]) / across
            assert got["mean_width_factor"] == pytest.approx(mean, rel=1e-12)
            assert got["extent_factor"] == pytest.approx(fe["extent_mm"][0] / extent, rel=1e-12)


PART = [
    {"kind": "S", "length_mm": 50.0},
    {"kind": "B", "angle_deg": 59.3, "radius_mm": 4.0, "axis": "h", "rotation_deg": 0.0},
    {"kind": "S", "length_mm": 25.0},
    {"kind": "B", "angle_deg": 60.4, "radius_mm": 4.0, "axis": "h", "rotation_deg": 0.0},
    {"kind": "S", "length_mm": 50.0},
]


@pytest.mark.parametrize("name", ["realistic", "ideal"])
def test_profiles_scan_what_they_say(tmp_path, name):
    wire = dict(variables.REFERENCE_WIRE)
    path = tmp_path / "part.stl"
    path.write_bytes(scanning.scan_part(PART, wire, seed=3, name=name))
    a = analyze_file(path, wire=wire).to_dict()
    bends = [e for e in a["elements"] if e["kind"] == "B"]
    assert [round(b["angle_deg"], 1) for b in bends] in ([59.3, 60.4], [60.4, 59.3])
    want = (
        bent_section.bent_section(4.5, 2.36, 0.7, 4.0, 0.1)["keystone_ratio"]
        if name == "realistic"
        else 1.0
    )
    for b in bends:
        assert b["keystone_ratio"] == pytest.approx(want, abs=0.02)
    assert bool(a["wire_from_nominal"]) == (name == "realistic")  # the table's side unseen


def test_an_unknown_profile_is_named():
    with pytest.raises(PlantError, match="realistic"):
        scanning.profile("perfect")


@pytest.mark.parametrize("seed", [3, 4])
def test_realistic_scans_read_the_bends_narrowing(tmp_path, seed):
    """The face on the table is never seen, yet the bends' widths read within the issue's 0.05
    mm of the swept polygon's, their mean narrowing (1.7 % here, 0.08 mm) included: the
    mid-width plane from the mirror of the seen edge arcs (geometry.mid_plane)."""
    from geometry.deformed_wire import bend_section_truth
    from geometry.wire import scanned_wire

    wire = dict(variables.REFERENCE_WIRE)
    path = tmp_path / "part.stl"
    path.write_bytes(scanning.scan_part(PART, wire, seed=seed, name="realistic"))
    a = analyze_file(path, wire=wire).to_dict()
    bends = [e for e in a["elements"] if e["kind"] == "B"]
    deformation = scanning.part_deformation(PART, wire, scanning.profile("realistic").stripped_mm)
    truth = bend_section_truth(PART, scanned_wire(wire), deformation)
    if bends[0]["angle_deg"] > bends[1]["angle_deg"]:  # read from the other end
        truth = truth[::-1]
    for b, t in zip(bends, truth):
        assert b["inner_width_mm"] == pytest.approx(t["inner_width_mm"], abs=0.05)
        assert b["outer_width_mm"] == pytest.approx(t["outer_width_mm"], abs=0.05)
