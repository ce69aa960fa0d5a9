"""Message conversion with real ROS 2 message classes (no DDS needed)."""

import numpy as np
import pytest

pytest.importorskip("sensor_msgs.msg", reason="ROS 2 message packages are not installed")

from mvpose_ros.core.geometry.camera import Camera  # noqa: E402
from mvpose_ros.errors import MvposeError  # noqa: E402
from mvpose_ros.ros.convert import (  # noqa: E402
    array_to_image,
    camera_info_to_camera,
    camera_to_camera_info,
    image_to_array,
    seconds_to_stamp,
    stamp_to_seconds,
)


def make_camera():
    angle = 0.3
    R = np.array([[1, 0, 0], [0, np.cos(angle), -np.sin(angle)], [0, np.sin(angle), np.cos(angle)]])
    return Camera(K=[[1000, 0, 500], [0, 1001, 480], [0, 0, 1]], R=R, t=[0.1, -0.2, 4.0], width=1000,
                  height=960, dist=[-0.2, 0.1, 0.001, -0.002, 0.01], dist_model="plumb_bob", name="cam_0")


def test_camera_info_round_trip():
    cam = make_camera()
    msg = camera_to_camera_info(cam, seconds_to_stamp(12.5))
    assert msg.header.frame_id == "cam_0_optical_frame" and msg.distortion_model == "plumb_bob"
    again = camera_info_to_camera(msg, cam)
    points = np.random.default_rng(0).normal(0, 0.5, (10, 3))
    np.testing.assert_allclose(again.project(points), cam.project(points))


def test_camera_info_with_zero_k_names_topic():
    msg = camera_to_camera_info(make_camera())
    msg.k = [0.0] * 9
    with pytest.raises(MvposeError, match=r"/cam_3/camera_info.*'k'"):
        camera_info_to_camera(msg, make_camera(), topic="/cam_3/camera_info")


@pytest.mark.parametrize(
    ("encoding", "shape", "dtype"),
    [("rgb8", (4, 5, 3), np.uint8), ("bgr8", (3, 7, 3), np.uint8), ("rgba8", (2, 3, 4), np.uint8),
     ("bgra8", (3, 2, 4), np.uint8), ("mono8", (6, 2, 1), np.uint8),
     ("mono16", (2, 3, 1), np.uint16), ("32FC17", (8, 8, 17), np.float32), ("32FC1", (5, 4, 1), np.float32)],
)
def test_image_round_trip(encoding, shape, dtype):
    pixels = (np.random.default_rng(1).uniform(0, 200, shape)).astype(dtype)
    msg = array_to_image(pixels, encoding, frame_id="f", stamp=seconds_to_stamp(1.25))
    assert msg.step == shape[1] * shape[2] * np.dtype(dtype).itemsize
    np.testing.assert_array_equal(image_to_array(msg), pixels)


def test_image_errors_name_topic():
    msg = array_to_image(np.zeros((4, 4, 3), np.uint8), "rgb8")
    msg.encoding = "yuv422_weird"
    with pytest.raises(MvposeError, match="/cam_1/image_raw.*yuv422_weird"):
        image_to_array(msg, topic="/cam_1/image_raw")
    msg = array_to_image(np.zeros((4, 4, 3), np.uint8), "rgb8")
    msg.height = 40
    with pytest.raises(MvposeError, match="/cam_1/image_raw"):
        image_to_array(msg, topic="/cam_1/image_raw")


def test_stamps():
    for value in (0.0, 1.5, 1700000000.123456789):
        assert abs(stamp_to_seconds(seconds_to_stamp(value)) - value) < 1e-6
