"""The demo's scene as a bag: the shipped motion clip seen by the real Human3.6M cameras of subject S9."""

from __future__ import annotations

from pathlib import Path

__all__ = ["DEMO_RIG", "build_demo_bag"]

#: The shipped rig the demo films with.
DEMO_RIG = "h36m_S9"


def build_demo_bag(path: Path, frames: int, image_scale: float) -> int:
    """Write the demo scene (shipped clip, H36M S9 cameras scaled by ``image_scale``) to bag ``path``."""
    from mvpose_ros.core.calibration import load_shipped_rig
    from mvpose_ros.io.synthetic import SyntheticScene, load_motion, write_synthetic_bag

    motion = load_motion("builtin")
    rig = load_shipped_rig(DEMO_RIG).scaled(image_scale)
    stride = max(1, motion.num_frames // frames)
    scene = SyntheticScene(rig, motion)
    return write_synthetic_bag(path, scene, num_frames=frames, stride=stride,
                               metadata={"subject": "S11", "action": "Walking", "subaction": 1,
                                         "rig": f"{DEMO_RIG} x {image_scale}"})
