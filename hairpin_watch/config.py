"""The cell's configuration: ``<cell>/cell.toml``.

Read with :mod:`tomllib`; written by hand-formatting (the file is meant to be read and edited by
people, so it carries comments). Every key has a default, so a partial file is fine; unknown keys
are an error (a typo must not silently fall back to a default).
"""

from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hairpin_watch.control import KALMAN_KEYS, LAWS, Settings
from hairpin_watch.errors import UserError
from hairpin_watch.r2r import Outliers
from plant_fmu.variables import REFERENCE_MATERIAL, REFERENCE_WIRE

CONFIG_NAME = "cell.toml"
FOLDERS = ("inbox", "params", "archive", "rejected", "recordings")
JOURNAL_NAME = "journal.sqlite"
LOG_NAME = "hairpin-watch.log"

SCAN_SUFFIXES = (".stl", ".ply", ".obj", ".pcd", ".xyz", ".asc")

#: Defaults, section by section; also the order and comments of a written cell.toml.
DEFAULTS: dict[str, dict[str, Any]] = {
    "cell": {
        "name": "cell",
        "design": "design.json",
        "designs": [],
        "part_pattern": "{part}_*",
        "parts_per_run": 6,
    },
    # nominal wire spec (conductor sizes; coating on top) and material: the paper's reference wire
    "wire": dict(REFERENCE_WIRE),
    "material": dict(REFERENCE_MATERIAL),
    "control": {
        "law": "kalman",
        "gain": 1.0,
        "level_gain": 0.5,
        "drift_gain": 0.1,
        "dead_band_deg": 0.0,
        "change_threshold": 4.0,
        "warmup_runs": 2.0,
        "drift_sd_deg": 0.05,
        "warmup_sd_deg": 0.02,
        "level_noise_deg": 0.01,
        "drift_noise_deg": 0.002,
        "identify_batch": False,
        "repeatability_deg": 0.02,
        "outlier_sigma": 5.0,
        "outlier_deg": 0.3,
        "max_deviation_deg": 10.0,
        "symmetric_parts": "average",
    },
    "tolerance": {
        "angle_deg": 0.0,
        "length_mm": 0.0,
    },
    "watch": {
        "observer": "native",
        "poll_interval_s": 1.0,
        "settle_s": 1.0,
        "patterns": ["*"],
        "ignore_patterns": ["*.tmp", "*.part", ".*", "*~"],
        "max_scan_mb": 500.0,
    },
    "recording": {
        "enabled": True,
        "mesh_cell_mm": 0.6,
        "mesh_every": 20,
    },
    "journal": {
        "backups": 3,
        "backup_every_min": 10.0,
    },
    "opcua": {
        "endpoint": "",
        "credentials": "",
        "retry_initial_s": 0.5,
        "retry_max_s": 10.0,
    },
}

COMMENTS: dict[str, str] = {
    "cell": "The cell: its name (recording ids are <name>-<YYYY-MM-DD>), its part types and how many\n"
    "measured parts make one run's mean deviation. design: a cell's single design file (relative\n"
    "to this folder; its programs in params/), designs: more design files, each with its programs\n"
    "in params/<part>/ (a running daemon takes in a design added here). part_pattern: where a scan's\n"
    "file name names its part ({part}; {run}: its run; * and ? as in a glob); a scan whose name names\n"
    "no known part is matched against every design by its elements.",
    "wire": "Nominal wire spec of the batch: copper conductor sizes; the enamel coating comes on top.",
    "material": "Nominal material: Young's modulus and the Swift flow curve K (eps0 + eps_p)^n.",
    "control": 'Run-to-run control (see README). law: "kalman" (a Kalman filter per bend of the\n'
    'offset, a steady drift (die wear) and a fading one (warm-up)), "dewma" (double EWMA:\n'
    'offset and drift), "ewma" (offset only) or "eq1" (the paper\'s eq. 1: target -= gain *\n'
    "deviation; gain 1 is the paper's). level_gain and drift_gain weigh a run's innovation for\n"
    "the EWMAs (the part of it within the run mean's standard error is not fed back). kalman:\n"
    "warmup_runs, the fading drift's time constant in runs; drift_sd_deg and warmup_sd_deg,\n"
    "what the steady and the fading drift per run may be before any is measured (1 sd);\n"
    "level_noise_deg and drift_noise_deg, how far the offset and the steady drift may wander\n"
    "per run (1 sd); it weighs each run by its mean's standard error. A deviation at or below\n"
    "dead_band_deg counts as 0. change_threshold: the CUSUM change detector's threshold in\n"
    "standard deviations (0: none); a change gets a full correction.\n"
    "identify_batch: estimate the batch's E and K and a machine offset through the\n"
    "metamodel when a run starts and at a change, and plan with them. Outliers: a bend of a\n"
    "part more than outlier_sigma robust spreads (1.4826 MAD over the run, at least\n"
    "repeatability_deg, the scanner's repeatability) or outlier_deg from the run's median is\n"
    "left out of that bend's mean; the part's other bends count, and the bend left out is\n"
    "taken as their part's fit (the part's offset on its other bends plus the bend's mean).\n"
    "A scan with a deviation above max_deviation_deg is rejected.\n"
    'symmetric_parts: for a design that reads the same from both ends, "average" the\n'
    "mirror bends (a scan cannot tell its first bend from its last), or trust the order\n"
    'the geometry model reports ("as-scanned": only with a fixture that always holds\n'
    "the part the same way on the scanner).",
    "tolerance": "The +- tolerance of every bend angle and straight length for the verdicts of the\n"
    "parts; 0 keeps the design's (its tolerance_deg / tolerance_mm, else 0.1 deg / 0.2 mm).",
    "watch": 'observer: "native" (inotify) or "polling" (network shares send no inotify events).\n'
    "A scan is taken on a close-after-write event, or when its size and mtime stay unchanged\n"
    "for settle_s. Files matching ignore_patterns are never touched. Only regular files of the\n"
    "cell's user are read: symlinks, FIFOs, sockets, devices, directories, files of another user\n"
    "and files larger than max_scan_mb (MB) are rejected unread.",
    "recording": "Rerun recording under recordings/: one per cell and day. mesh_cell_mm is the vertex\n"
    "clustering size used to decimate the logged mesh (0 logs the full mesh). The mesh is logged\n"
    "for a part out of tolerance or left out of its run's mean and for every mesh_every-th scan\n"
    "(0: only those); other parts log their centerline and elements (a few KiB each).",
    "journal": "Rolling backups of journal.sqlite in journal-backups/: one at start and one after a\n"
    "program when the newest is older than backup_every_min; the newest `backups` are kept.",
    "opcua": "OPC UA job hand-off beside params/ (empty endpoint: none): the machine's endpoint\n"
    "(opc.tcp://HOST:PORT) and the credentials file (default opcua/credentials.toml, mode 0600;\n"
    "the password is never written here). Certificates and trust: `hairpin-watch opcua`.\n"
    "While the machine cannot be reached, a delivery is tried again after retry_initial_s,\n"
    "doubling up to retry_max_s (seconds).",
}


@dataclass
class CellConfig:
    """A cell folder's configuration (the parsed cell.toml)."""

    cell_dir: Path
    data: dict[str, dict[str, Any]]

    # convenient accessors --------------------------------------------------------------
    @property
    def name(self) -> str:
        return str(self.data["cell"]["name"])

    @property
    def design_path(self) -> Path:
        """The first design file (a one-design cell's only one)."""
        return self.design_paths[0]

    @property
    def design_paths(self) -> list[Path]:
        """Every design file: ``cell.design`` (when set) first, then ``cell.designs``."""
        names = [self.data["cell"]["design"]] if self.data["cell"]["design"] else []
        return [self.path_in_cell(n) for n in names + list(self.data["cell"]["designs"])]

    @property
    def flat_design(self) -> Path | None:
        """The design whose programs are in ``params/`` itself (``cell.design``), else None."""
        name = self.data["cell"]["design"]
        return self.path_in_cell(name) if name else None

    def path_in_cell(self, name: str) -> Path:
        p = Path(name)
        return p if p.is_absolute() else self.cell_dir / p

    @property
    def part_pattern(self) -> str:
        return str(self.data["cell"]["part_pattern"])

    @property
    def opcua(self) -> dict[str, str]:
        """``endpoint`` ("" when there is no hand-off) and ``credentials`` (a path or "")."""
        return {k: str(self.data["opcua"][k]) for k in ("endpoint", "credentials")}

    @property
    def opcua_retry_s(self) -> tuple[float, float]:
        """The hand-off's back-off while the machine is unreachable: the first wait and the
        most it doubles to, s."""
        o = self.data["opcua"]
        return float(o["retry_initial_s"]), float(o["retry_max_s"])

    @property
    def parts_per_run(self) -> int:
        return int(self.data["cell"]["parts_per_run"])

    @property
    def wire(self) -> dict[str, float]:
        return {k: float(v) for k, v in self.data["wire"].items()}

    @property
    def material(self) -> dict[str, float]:
        return {k: float(v) for k, v in self.data["material"].items()}

    @property
    def control(self) -> dict[str, Any]:
        return {
            k: v if isinstance(v, (str, bool)) else float(v)
            for k, v in self.data["control"].items()
        }

    @property
    def settings(self) -> Settings:
        """The control law and its parameters."""
        c = self.data["control"]
        return Settings(
            law=c["law"],
            gain=float(c["gain"]),
            level_gain=float(c["level_gain"]),
            drift_gain=float(c["drift_gain"]),
            dead_band_deg=float(c["dead_band_deg"]),
            change_threshold=float(c["change_threshold"]),
            **{key: float(c[key]) for key in KALMAN_KEYS},
        )

    @property
    def outliers(self) -> Outliers:
        c = self.data["control"]
        return Outliers(
            floor_deg=float(c["repeatability_deg"]),
            limit_sigma=float(c["outlier_sigma"]),
            max_deg=float(c["outlier_deg"]),
        )

    @property
    def identify_batch(self) -> bool:
        return bool(self.data["control"]["identify_batch"])

    @property
    def tolerance(self) -> dict[str, float]:
        return {k: float(v) for k, v in self.data["tolerance"].items()}

    @property
    def watch(self) -> dict[str, Any]:
        return self.data["watch"]

    @property
    def recording(self) -> dict[str, Any]:
        return self.data["recording"]

    @property
    def max_scan_bytes(self) -> int:
        return int(float(self.data["watch"]["max_scan_mb"]) * 1e6)

    @property
    def journal(self) -> dict[str, Any]:
        return self.data["journal"]

    def folder(self, name: str) -> Path:
        return self.cell_dir / name

    @property
    def journal_path(self) -> Path:
        return self.cell_dir / JOURNAL_NAME

    @property
    def log_path(self) -> Path:
        return self.cell_dir / LOG_NAME


def _check(data: dict[str, Any], source: str) -> dict[str, dict[str, Any]]:
    """Merge ``data`` over the defaults and check every value's type and range."""
    out = copy.deepcopy(DEFAULTS)
    for section, values in data.items():
        if section not in DEFAULTS:
            raise UserError(f"{source}: unknown section [{section}] (known: {', '.join(DEFAULTS)})")
        if not isinstance(values, dict):
            raise UserError(f"{source}: [{section}] must be a table")
        for key, value in values.items():
            if key not in DEFAULTS[section]:
                raise UserError(f"{source}: unknown key {section}.{key}")
            default = DEFAULTS[section][key]
            where = f"{source}: {section}.{key}"
            if isinstance(default, bool):
                if not isinstance(value, bool):
                    raise UserError(f"{where} must be true or false, got {value!r}")
            elif isinstance(default, (int, float)):
                if (
                    isinstance(value, bool)
                    or not isinstance(value, (int, float))
                    or not math.isfinite(value)
                ):
                    raise UserError(f"{where} must be a number, got {value!r}")
                if isinstance(default, int) and not isinstance(value, int):
                    raise UserError(f"{where} must be an integer, got {value!r}")
            elif isinstance(default, str):
                if not isinstance(value, str):
                    raise UserError(f"{where} must be a string, got {value!r}")
            elif isinstance(default, list):
                if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                    raise UserError(f"{where} must be a list of strings")
            out[section][key] = value
    c, w = out["control"], out["watch"]
    if out["recording"]["mesh_every"] < 0:
        raise UserError(f"{source}: recording.mesh_every must be 0 or more")
    if out["cell"]["parts_per_run"] < 1:
        raise UserError(f"{source}: cell.parts_per_run must be at least 1")
    if c["law"] not in LAWS:
        raise UserError(
            f"{source}: control.law must be one of {', '.join(map(repr, LAWS))}, got {c['law']!r}"
        )
    for key in ("gain", "level_gain"):
        if not 0.0 < c[key] <= 1.0:
            raise UserError(f"{source}: control.{key} must be in (0, 1], got {c[key]:g}")
    if not 0.0 <= c["drift_gain"] <= 1.0:
        raise UserError(f"{source}: control.drift_gain must be in [0, 1], got {c['drift_gain']:g}")
    for key in ("dead_band_deg", "max_deviation_deg", "outlier_deg", "outlier_sigma"):
        if c[key] < 0:
            raise UserError(f"{source}: control.{key} must not be negative")
    for key in KALMAN_KEYS:
        if c[key] < 0:
            raise UserError(f"{source}: control.{key} must not be negative")
    if c["change_threshold"] < 0:
        raise UserError(f"{source}: control.change_threshold must not be negative")
    if c["repeatability_deg"] <= 0:
        raise UserError(f"{source}: control.repeatability_deg must be positive")
    for key in ("angle_deg", "length_mm"):
        if out["tolerance"][key] < 0:
            raise UserError(f"{source}: tolerance.{key} must not be negative (0: the design's)")
    if c["symmetric_parts"] not in ("average", "as-scanned"):
        raise UserError(
            f'{source}: control.symmetric_parts must be "average" or '
            f'"as-scanned", got {c["symmetric_parts"]!r}'
        )
    if w["observer"] not in ("native", "polling"):
        raise UserError(
            f'{source}: watch.observer must be "native" or "polling", got {w["observer"]!r}'
        )
    if w["poll_interval_s"] <= 0 or w["settle_s"] <= 0 or w["max_scan_mb"] <= 0:
        raise UserError(
            f"{source}: watch.poll_interval_s, watch.settle_s and watch.max_scan_mb must be positive"
        )
    if out["journal"]["backups"] < 1 or out["journal"]["backup_every_min"] < 0:
        raise UserError(
            f"{source}: journal.backups must be at least 1, journal.backup_every_min not negative"
        )
    _check_parts(out, source)
    if not out["cell"]["name"] or any(ch in out["cell"]["name"] for ch in "/\\ "):
        raise UserError(f"{source}: cell.name must be a non-empty word without / or spaces")
    return out


def _check_parts(out: dict[str, dict[str, Any]], source: str) -> None:
    """The part types, their file-name pattern and the OPC UA endpoint."""
    cell, endpoint = out["cell"], out["opcua"]["endpoint"]
    if not cell["design"] and not cell["designs"]:
        raise UserError(f"{source}: cell.design or cell.designs must name a design file")
    if "{part}" not in cell["part_pattern"]:
        raise UserError(f"{source}: cell.part_pattern must contain {{part}}")
    if endpoint and not endpoint.startswith("opc.tcp://"):
        raise UserError(f"{source}: opcua.endpoint must be opc.tcp://HOST:PORT, got {endpoint!r}")
    first_s, most_s = out["opcua"]["retry_initial_s"], out["opcua"]["retry_max_s"]
    if not 0 < first_s <= most_s:
        raise UserError(
            f"{source}: opcua.retry_initial_s must be positive and at most opcua.retry_max_s, "
            f"got {first_s:g} and {most_s:g}"
        )


def load_config(cell_dir: str | Path) -> CellConfig:
    """Read ``<cell_dir>/cell.toml``; raise UserError when it is missing or wrong."""
    cell_dir = Path(cell_dir)
    path = cell_dir / CONFIG_NAME
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise UserError(
            f"{cell_dir} is no cell folder (no {CONFIG_NAME}); create one with `hairpin-watch init`"
        ) from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: not valid TOML ({str(exc).splitlines()[0]})") from None
    return CellConfig(cell_dir=cell_dir, data=_check(data, str(path)))


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"')
        return f'"{escaped}"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} to TOML")


def format_config(data: dict[str, dict[str, Any]]) -> str:
    """Hand-formatted TOML text with comments, sections in the order of DEFAULTS."""
    lines = ["# hairpin-watch cell configuration (see `hairpin-watch init --help`)", ""]
    for section in DEFAULTS:
        for comment in COMMENTS[section].splitlines():
            lines.append(f"# {comment}")
        lines.append(f"[{section}]")
        for key in DEFAULTS[section]:
            lines.append(f"{key} = {_toml_value(data[section][key])}")
        lines.append("")
    return "\n".join(lines)


def write_config(cell_dir: str | Path, overrides: dict[str, dict[str, Any]]) -> Path:
    """Write ``cell.toml`` (defaults with ``overrides``), checked the same way it is read."""
    cell_dir = Path(cell_dir)
    path = cell_dir / CONFIG_NAME
    data = _check(overrides, str(path))
    # floats stay floats in the file even when given as ints (1 -> 1.0), so the file reads back
    for section, values in DEFAULTS.items():
        for key, default in values.items():
            if isinstance(default, float) and not isinstance(default, bool):
                data[section][key] = float(data[section][key])
    path.write_text(format_config(data), encoding="utf-8")
    return path
