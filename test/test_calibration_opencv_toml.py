"""OpenCV / Pose2Sim TOML: reading the real layout, writing, round trip, refusals."""

from dataclasses import replace

import cv2
import numpy as np
import pytest

from mvpose_ros.core.calibration import load_rig, load_shipped_rig, save_rig
from mvpose_ros.core.calibration.opencv_toml import load_opencv_toml, opencv_toml_text
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.errors import MvposeError

#: Pose2Sim's layout as its calibration step writes it (values: cam01 of the Pose2Sim demo rig as
#: read from its Qualisys file; rotation and translation are the OpenCV rvec/tvec of that camera).
POSE2SIM_TOML = """\
[cam_01]
name = "cam_01"
size = [ 1080.0, 1920.0,]
matrix = [ [ 1681.244873046875, 0.0, 532.97369384375,], [ 0.0, 1681.075439453125, 948.137390140625,], \
[ 0.0, 0.0, 1.0,],]
distortions = [ -0.046183, 0.139983, 0.000608, 0.00069,]
rotation = [ 1.6883, 1.0483, -0.4196,]
translation = [ 0.3211, 0.9563, 2.8907,]
fisheye = false

[metadata]
adjusted = false
error = 0.0
"""


def test_reads_pose2sim_layout(tmp_path):
    path = tmp_path / "Calib.toml"
    path.write_text(POSE2SIM_TOML)
    rig = load_rig(path)
    camera = rig["cam_01"]
    assert rig.names == ["cam_01"] and (camera.width, camera.height) == (1080, 1920)
    assert camera.K[0, 0] == 1681.244873046875 and camera.K[1, 2] == 948.137390140625
    np.testing.assert_array_equal(camera.dist, [-0.046183, 0.139983, 0.000608, 0.00069, 0.0])
    np.testing.assert_allclose(camera.R, cv2.Rodrigues(np.array([1.6883, 1.0483, -0.4196]))[0])
    np.testing.assert_array_equal(camera.t, [0.3211, 0.9563, 2.8907])
    # These rvec/tvec are the shipped Pose2Sim rig's cam01 to 4 decimals: same camera centre.
    shipped = load_shipped_rig("pose2sim_single")["cam01"]
    np.testing.assert_allclose(camera.center, shipped.center, atol=2e-3)


def test_write_read_round_trip(tmp_path):
    rig = load_shipped_rig("pose2sim_single")
    path = save_rig(rig, tmp_path / "out" / "calib.toml")[0]
    back = load_opencv_toml(path)
    assert back.names == rig.names
    for a, b in zip(rig, back):
        assert (a.width, a.height) == (b.width, b.height)
        assert np.array_equal(a.K, b.K) and np.array_equal(a.t, b.t) and np.array_equal(a.dist, b.dist)
        np.testing.assert_allclose(b.R, a.R, atol=1e-14)
    assert "[metadata]" in path.read_text()


def test_names_that_need_quoting_and_no_distortion(tmp_path):
    rig = load_shipped_rig("h36m_S9")
    cameras = [replace(c, name=f"cam {c.name}", dist_model="none", dist=np.zeros(0)) for c in rig]
    text = opencv_toml_text(CameraRig(tuple(cameras)))
    assert '["cam 54138969"]' in text
    path = tmp_path / "q.toml"
    path.write_text(text)
    back = load_opencv_toml(path)
    assert back.names[0] == "cam 54138969"
    assert back[0].dist_model == "plumb_bob" and not np.any(back[0].dist)


def test_refusals(tmp_path):
    with pytest.raises(MvposeError, match="h36m distortion model.*plumb_bob"):
        save_rig(load_shipped_rig("h36m_S1"), tmp_path / "h36m.toml")
    path = tmp_path / "bad.toml"
    for edit, pattern in [
        (("fisheye = false", "fisheye = true"), r"\[cam_01\]: fisheye calibrations are not supported"),
        (("distortions = [ -0.046183, 0.139983, 0.000608, 0.00069,]", "distortions = [1.0, 2.0]"),
         r"\[cam_01\]: field 'distortions'"),
        (("size = [ 1080.0, 1920.0,]", "size = [ 1080.5, 1920.0,]"), r"\[cam_01\]: field 'size' width.*integer"),
        (("rotation = [ 1.6883, 1.0483, -0.4196,]", "rotation = [ 1.9520, 0.7416]"), r"\[cam_01\]: field 'rotation'"),
        (("translation = [ 0.3211, 0.9563, 2.8907,]\n", ""), r"\[cam_01\]: missing field\(s\) translation"),
        (("[cam_01]", "[cam_01"), "not valid TOML"),
    ]:
        path.write_text(POSE2SIM_TOML.replace(*edit))
        with pytest.raises(MvposeError, match=pattern) as info:
            load_opencv_toml(path)
        assert str(path) in str(info.value)
    path.write_text("[metadata]\nadjusted = false\n")
    with pytest.raises(MvposeError, match="no camera tables"):
        load_opencv_toml(path)
