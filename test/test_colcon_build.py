"""The tree builds with colcon (as on a real ROS 2 install) and puts executables under lib/mvpose_ros."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
IGNORE = shutil.ignore_patterns(".venv", ".git", "build", "install", "log", "__pycache__", "*.egg-info",
                                ".pytest_cache", ".ruff_cache", "bench", "test")


def test_colcon_build_installs_executables(tmp_path):
    colcon = Path(sys.executable).with_name("colcon")
    if not colcon.exists():
        pytest.skip("colcon is not installed in this environment (pip install colcon-core colcon-ros)")
    shutil.copytree(ROOT, tmp_path / "src" / "mvpose_ros", ignore=IGNORE)
    result = subprocess.run(
        [str(colcon), "--log-base", "log", "build", "--base-paths", "src",
         "--build-base", "build", "--install-base", "install"],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    prefix = tmp_path / "install" / "mvpose_ros"
    lib = prefix / "lib" / "mvpose_ros"
    executables = sorted(p.name for p in lib.iterdir())
    entry_points = ("mvpose", "sync_node", "fusion_node", "rpsm_node", "replay_node", "eval_node")
    assert set(entry_points) <= set(executables), executables
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / "mvpose_ros").is_file()
    assert (prefix / "share" / "mvpose_ros" / "package.xml").is_file()
