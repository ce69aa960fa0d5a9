"""CameraCache: a camera is rebuilt from CameraInfo only when its info or its rig pose changes."""

import dataclasses

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

from mvpose_ros.core.calibration import load_shipped_rig  # noqa: E402
from mvpose_ros.errors import MvposeError  # noqa: E402
from mvpose_ros.ros.camera_cache import CameraCache  # noqa: E402
from mvpose_ros.ros.convert import camera_info_to_camera, camera_to_camera_info  # noqa: E402
from mvpose_ros.ros.sync import ns_to_stamp  # noqa: E402


def test_same_info_and_pose_give_the_same_objects_and_changes_rebuild():
    rig = load_shipped_rig("h36m_S9")
    built = []
    cache = CameraCache(derive=lambda cam: built.append(cam.name) or cam.scaled(0.5))
    info = camera_to_camera_info(rig[0], ns_to_stamp(1))
    first, half = cache.camera("cam_0", info, rig[0], "/cam_0/camera_info")
    np.testing.assert_allclose(first.K, camera_info_to_camera(info, rig[0]).K)
    again = camera_to_camera_info(rig[0], ns_to_stamp(2))  # a new message, new stamp, same fields
    assert cache.camera("cam_0", again, rig[0], "/cam_0/camera_info") == (first, half) and len(built) == 1
    assert cache.camera("cam_0", again, rig[0], "/x")[0] is first
    zoomed = camera_to_camera_info(rig[0], ns_to_stamp(3))
    zoomed.k[0] *= 1.1
    assert cache.camera("cam_0", zoomed, rig[0], "/x")[0].K[0, 0] == pytest.approx(first.K[0, 0] * 1.1)
    moved = dataclasses.replace(rig[0], t=rig[0].t + 0.1)  # a new /rig/calibration
    np.testing.assert_allclose(cache.camera("cam_0", zoomed, moved, "/x")[0].t, moved.t)
    assert len(built) == 3


def test_rig_object_is_kept_while_the_cameras_are_the_same():
    rig = load_shipped_rig("h36m_S9")
    cache = CameraCache()
    cams = [cache.camera(f"cam_{k}", camera_to_camera_info(c), c, "/x")[0] for k, c in enumerate(rig)]
    first = cache.rig(cams)
    assert cache.rig(list(cams)) is first and len(first) == 4
    assert cache.rig(cams[:3]) is not first and len(cache.rig(cams[:3])) == 3


def test_a_bad_info_is_refused_every_time_naming_its_topic():
    rig = load_shipped_rig("h36m_S9")
    cache = CameraCache()
    info = camera_to_camera_info(rig[0])
    info.k = [0.0] * 9
    for _ in range(2):
        with pytest.raises(MvposeError, match="/cam_0/camera_info"):
            cache.camera("cam_0", info, rig[0], "/cam_0/camera_info")
