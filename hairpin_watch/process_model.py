"""The seam to the process metamodel (``models.runtime``) for one design on one wire.

Kept thin on purpose: everything the daemon needs from the metamodel passes through
:class:`ProcessModel` (forward: die angle -> angle after springback; inverse: wanted angle -> die
angle), for the nominal material or a batch's estimated Young's modulus and flow stress.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from hairpin_watch.design import Design
from hairpin_watch.planning import bend_specs

MATERIAL_KEYS = ("youngs_modulus_gpa", "swift_k_mpa")


def load_metamodel(path: Any = None) -> Any:
    from models.runtime import Metamodel

    return Metamodel.load(path) if path is not None else Metamodel.load()


class ProcessModel:
    """The metamodel for a design's bends: ``forward(bend_deg, material)`` (n,) -> (n,) angle
    after springback, deg; ``inverse(target_deg, material)`` -> (bend_deg, residual_deg, inside,
    reasons), an ``InverseFn`` of :mod:`hairpin_watch.control`. ``material`` (E and K) defaults to
    the nominal one; ``bounds`` are the metamodel's validity for (E, K)."""

    def __init__(
        self,
        metamodel: Any,
        design: Design,
        wire: Mapping[str, float],
        material: Mapping[str, float],
    ):
        self.metamodel = metamodel
        self.design = design
        self.wire = dict(wire)
        self.material = dict(material)
        # coating and Swift eps0/n are no inputs of the metamodel: a wire that differs there is
        # outside its validity as a whole (as in hairpin_watch.planning.first_program)
        check = getattr(metamodel, "check_fixed", None)
        self.fixed: str | None = check(self.wire, self.material) if check else None
        validity = getattr(metamodel, "validity", {})
        e_lo, e_hi = validity.get("youngs_modulus_gpa", (0.0, np.inf))
        k_lo, k_hi = validity.get("swift_k_mpa", (0.0, np.inf))
        self.bounds = ((float(e_lo), float(e_hi)), (float(k_lo), float(k_hi)))

    def _spec(self, material: Mapping[str, float] | None) -> np.ndarray:
        return bend_specs(self.design, self.wire, {**self.material, **(material or {})})

    def forward(
        self, bend_deg: np.ndarray, material: Mapping[str, float] | None = None
    ) -> np.ndarray:
        """(n,) die angles -> (n,) angles after springback (deg) the metamodel predicts.
        Raises models' MetamodelError outside its validity (nothing is extrapolated)."""
        from models.runtime import BEND

        x = np.insert(self._spec(material), BEND, np.asarray(bend_deg, float), axis=1)
        return np.asarray(bend_deg, float) - self.metamodel.predict(x)

    def inverse(
        self, target_deg: np.ndarray, material: Mapping[str, float] | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str | None]]:
        """Die angles for the wanted angles (n,) deg: (bend_deg, residual_deg, inside, reasons).
        A bend whose die angle would leave the validity comes back at the bound it needs to
        pass (inside False, with the reason)."""
        result = self.metamodel.inverse(np.asarray(target_deg, dtype=float), self._spec(material))
        reasons = list(getattr(result, "reason", None) or [None] * len(self.design.bends))
        inside = np.asarray(result.inside, bool).copy()
        if self.fixed:
            inside[:] = False
            reasons = [r or self.fixed for r in reasons]
        return (
            np.asarray(result.bend_deg, float),
            np.asarray(result.residual_deg, float),
            inside,
            reasons,
        )


def inverse_for(metamodel: Any, design: Design, wire: dict[str, float], material: dict[str, float]):
    """An ``InverseFn`` (see hairpin_watch.control) for the design's bends on the nominal
    material: target_deg (n,) -> (bend_deg (n,), residual_deg (n,), inside (n,) bool, reasons)."""
    return ProcessModel(metamodel, design, wire, material).inverse


def nominal_springback(metamodel: Any):
    """A ``SpringbackFn`` of :mod:`hairpin_watch.machine_model`: per bend (axis (n,), die
    radius (n,) mm, die angle (n,) deg) on a nominal wire and material (mappings, as a program
    records them) the metamodel's springback (n,) deg, nan where a bend is outside its validity
    (nothing is extrapolated)."""
    from models.runtime import metamodel_inputs

    def springback(
        axis: Any,
        die_radius_mm: np.ndarray,
        bend_deg: np.ndarray,
        wire: Mapping[str, float],
        material: Mapping[str, float],
    ) -> np.ndarray:
        x = np.array(
            [
                metamodel_inputs({"axis": a, "radius_mm": r}, wire, material, u)
                for a, r, u in zip(axis, die_radius_mm, bend_deg)
            ]
        ).reshape(-1, 7)
        inside = np.array([r is None for r in metamodel.check(x)], bool)
        out = np.full(len(x), np.nan)
        if inside.any():
            out[inside] = metamodel.predict(x[inside])
        return out

    return springback
