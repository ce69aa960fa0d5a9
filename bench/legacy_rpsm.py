"""The RPSM as it was at commit acb2ad8, importable beside today's code, for before/after benchmarks.

``load()`` extracts ``mvpose_ros/`` of that commit with ``git archive`` into a folder under the system's
temp directory as a package named ``mvpose_legacy`` (every ``mvpose_ros`` import inside it renamed), and
imports it: the old ``estimate_psm``, ``RpsmConfig``, ``HeatmapViews`` run in the same process as the new
ones, sharing numpy and torch, so speed ratios and accuracy tables compare like with like. Nothing of
the old code is kept in the repository; the commit is the copy.
"""

from __future__ import annotations

import importlib
import io
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]
COMMIT = "acb2ad8"


def load(commit: str = COMMIT, name: str = "mvpose_legacy") -> ModuleType:
    """The ``name`` package of ``commit`` (extracted once per commit, then reused).

    Another name loads a second commit beside the first.
    """
    base = Path(tempfile.gettempdir()) / (f"mvpose_legacy_{commit}" if name == "mvpose_legacy" else f"{name}_{commit}")
    package = base / name
    if not (package / "__init__.py").is_file():
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", commit, "mvpose_ros"],
                                 check=True, capture_output=True).stdout
        staging = Path(tempfile.mkdtemp(prefix=f"mvpose_legacy_{commit}_"))
        with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
            tar.extractall(staging, filter="data")
        for source in (staging / "mvpose_ros").rglob("*.py"):
            source.write_text(source.read_text().replace("mvpose_ros", name))
        base.mkdir(parents=True, exist_ok=True)
        if not package.exists():
            (staging / "mvpose_ros").rename(package)
    if str(base) not in sys.path:
        sys.path.insert(0, str(base))
    return importlib.import_module(name)


def pictorial() -> ModuleType:
    """The old ``core.pose3d.pictorial`` (``estimate_psm``, ``RpsmConfig``)."""
    load()
    return importlib.import_module("mvpose_legacy.core.pose3d.pictorial")


def views() -> ModuleType:
    """The old ``core.heatmaps.views`` (``HeatmapViews``)."""
    load()
    return importlib.import_module("mvpose_legacy.core.heatmaps.views")
