"""Where a node gets the cameras' world poses: a rig file parameter, or a bag's latched rig topic.

CameraInfo carries intrinsics only, so every node that needs world geometry looks the pose up here by
the CameraInfo's ``frame_id`` (the rig camera with that frame_id; a camera whose name equals the
camera namespace is the fallback). With ``rig_file`` set the file wins; else ``/rig/calibration``
(std_msgs/String holding rig YAML, transient local, as bags and replay_node provide) is used.
"""

from __future__ import annotations

from pathlib import Path

import yaml
from std_msgs.msg import String

from mvpose_ros.core.calibration import load_rig, load_shipped_rig
from mvpose_ros.core.calibration.rig_yaml import rig_from_dict
from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.errors import MvposeError
from mvpose_ros.ros.qos import status_qos

__all__ = ["RIG_TOPIC", "RigSource", "load_rig_spec"]

RIG_TOPIC = "/rig/calibration"


def load_rig_spec(spec: str) -> CameraRig:
    """A rig from a file path, or a shipped rig name ('h36m_S9'). Raises MvposeError naming it."""
    if Path(spec).exists():
        return load_rig(spec)
    if "/" not in spec:
        return load_shipped_rig(spec)
    raise MvposeError(f"parameter 'rig_file': '{spec}' does not exist")


class RigSource:
    """The rig of a node: ``rig`` is None until known; ``pose_for(frame_id, cam)`` finds a camera."""

    def __init__(self, node, rig_file: str) -> None:
        self.node = node
        self.rig: CameraRig | None = load_rig_spec(rig_file) if rig_file else None
        if self.rig is None:
            node.create_subscription(String, RIG_TOPIC, self._on_rig, status_qos())

    def _on_rig(self, msg: String) -> None:
        try:
            self.rig = rig_from_dict(yaml.safe_load(msg.data), f"topic {RIG_TOPIC}")
        except (MvposeError, yaml.YAMLError) as exc:
            self.node.get_logger().error(f"ignoring {RIG_TOPIC}: {exc}")

    def pose_for(self, frame_id: str, cam: str) -> Camera | None:
        """The rig camera with this optical ``frame_id`` (or named ``cam``); None when unknown."""
        if self.rig is None:
            return None
        for camera in self.rig:
            if frame_id and camera.frame_id == frame_id:
                return camera
        for camera in self.rig:
            if camera.name == cam:
                return camera
        return None
