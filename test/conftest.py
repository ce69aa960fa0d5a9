"""Shared test setup: locate ../shared, keep DDS traffic on this machine."""

import os
from pathlib import Path

import pytest

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

try:  # large messages between test processes go over shared memory, not lossy UDP fragments
    from mvpose_ros.ros.qos import use_shm_profile
except ImportError:  # ROS 2 Python packages absent: the DDS tests skip themselves
    pass
else:
    use_shm_profile()

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED = REPO_ROOT.parent / "shared"


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The read-only ../shared folder; tests that need it skip when it is absent."""
    if not (SHARED / "data").is_dir():
        pytest.skip(f"shared data folder {SHARED} is not present (clean clone without ../shared)")
    return SHARED
