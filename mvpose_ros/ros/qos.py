"""QoS profiles of the mvpose graph and the Fast DDS shared-memory transport profile.

Inputs from cameras are best-effort by default (a late frame is worth less than the next one; a
best-effort subscription also matches reliable publishers); outputs are reliable (they match both
kinds of subscribers); status topics are latched (transient local, depth 1) so a late ``ros2 topic
echo`` sees the last report.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from mvpose_ros.errors import MvposeError

__all__ = ["QOS_CHOICES", "input_qos", "output_qos", "status_qos", "shm_profile_path", "use_shm_profile",
           "PROFILES_ENV"]

#: Values of the nodes' ``input_qos`` parameter.
QOS_CHOICES = ("sensor_data", "reliable")
#: The environment variable Fast DDS reads its default XML profile from.
PROFILES_ENV = "FASTDDS_DEFAULT_PROFILES_FILE"
_PROFILE_NAME = "fastdds_shm.xml"


def input_qos(kind: str, depth: int) -> QoSProfile:
    """Subscription QoS for camera streams: ``sensor_data`` (best effort) or ``reliable``, keep last ``depth``."""
    if kind not in QOS_CHOICES:
        raise MvposeError(f"parameter 'input_qos': '{kind}' is not one of {list(QOS_CHOICES)}")
    reliability = ReliabilityPolicy.BEST_EFFORT if kind == "sensor_data" else ReliabilityPolicy.RELIABLE
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=DurabilityPolicy.VOLATILE)


def output_qos(depth: int) -> QoSProfile:
    """Publisher QoS for per-frame outputs: reliable, volatile, keep last ``depth``."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def status_qos() -> QoSProfile:
    """Latched status topics: reliable, transient local, depth 1."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def shm_profile_path() -> Path:
    """Where ``fastdds_shm.xml`` is: the ament share dir, the pip prefix's share dir, or the source tree.

    Raises MvposeError listing the places looked at when none holds it.
    """
    candidates = []
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            candidates.append(Path(get_package_share_directory("mvpose_ros")) / "config" / _PROFILE_NAME)
        except (PackageNotFoundError, LookupError, OSError, ValueError):  # not in an ament install
            pass
    except ImportError:
        pass
    candidates.append(Path(sys.prefix) / "share" / "mvpose_ros" / "config" / _PROFILE_NAME)
    candidates.append(Path(__file__).resolve().parents[2] / "config" / _PROFILE_NAME)
    for path in candidates:
        if path.is_file():
            return path
    raise MvposeError(f"Fast DDS profile {_PROFILE_NAME} not found (looked in {[str(p) for p in candidates]})")


def use_shm_profile(environ: dict | None = None) -> str:
    """Point Fast DDS at the shared-memory profile unless the user set ``FASTDDS_DEFAULT_PROFILES_FILE``.

    Call before ``rclpy.init``. An empty value set by the user counts as set (and disables it).
    Returns the value in effect.
    """
    environ = os.environ if environ is None else environ
    if PROFILES_ENV not in environ:
        environ[PROFILES_ENV] = str(shm_profile_path())
    return environ[PROFILES_ENV]
