"""What a plant installs: the wheel built from the repository (``pip install .`` on a cell's
machine, the systemd unit's /opt/hairpin-watch/.venv) holds every module and data file the code
reads, not only what an editable install finds in the source tree."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("hairpin_watch", "geometry", "models", "plant_fmu")
#: tracked files in the packages that no code reads (a record of FE runs, a training plot)
NOT_SHIPPED = {"models/fe/data/draw_runs.json", "models/springback_training.png"}


def _tracked() -> list[str]:
    out = subprocess.run(
        ["git", "ls-files", *PACKAGES], cwd=REPO, capture_output=True, text=True, check=True
    )
    return [line for line in out.stdout.splitlines() if line not in NOT_SHIPPED]


def test_the_wheel_holds_every_module_and_data_file_and_the_cli(tmp_path):
    tracked = _tracked()
    src = tmp_path / "src"  # a copy: an in-tree build would leave build/ in the repository
    for name in ["pyproject.toml", "README.md", *tracked]:
        (src / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / name, src / name)
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "--no-build-isolation"]
        + ["--quiet", "-w", str(tmp_path / "dist")],
        check=True,
        capture_output=True,
    )
    (wheel,) = (tmp_path / "dist").glob("hairpin_watch-*.whl")
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        (entry,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
        entry_points = z.read(entry).decode()
    missing = sorted(set(tracked) - names)
    assert not missing, missing
    assert "hairpin-watch = hairpin_watch.cli:main" in entry_points
