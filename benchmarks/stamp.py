"""The first line a benchmark prints: the commit and the package versions its figures came from.

Figures of the same code have differed between machines whose venvs were built on different days
(``make setup`` takes the newest versions pyproject.toml allows); with this line two tables can be
told apart by what they ran on."""

from __future__ import annotations

import platform
import subprocess
from importlib import metadata
from pathlib import Path

PACKAGES = ("numpy", "scipy", "open3d", "trimesh", "onnxruntime", "rerun-sdk", "fmpy")


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(
        ["git", "-C", str(repo), *args], capture_output=True, text=True, check=True, timeout=10
    ).stdout.strip()


def commit(repo: Path) -> str:
    """The short commit of ``repo``, with '+changes' when its tree differs from it."""
    try:
        sha = _git(repo, "rev-parse", "--short", "HEAD")
        dirty = _git(repo, "status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return "no git"
    return sha + ("+changes" if dirty else "")


def environment(repo: Path) -> str:
    """'commit 102698d, python 3.11.2, numpy 2.4.6, ...' (a package not installed says so)."""
    versions = []
    for name in PACKAGES:
        try:
            versions.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            versions.append(f"{name} not installed")
    return ", ".join([f"commit {commit(repo)}", f"python {platform.python_version()}", *versions])
