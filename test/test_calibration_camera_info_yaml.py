"""ROS camera_info YAML: the camera_calibration_parsers layout, read, written, combined with poses."""

from dataclasses import replace

import numpy as np
import pytest
import yaml

from mvpose_ros.core.calibration import load_rig, load_shipped_rig, save_rig, shipped_rig_path
from mvpose_ros.core.calibration.camera_info_yaml import (
    camera_from_camera_info_yaml,
    camera_info_yaml_text,
    load_camera_info_yaml,
)
from mvpose_ros.errors import MvposeError

#: A file as ROS 2's camera_calibration writes it (numbers: the Pose2Sim demo's cam03).
ROS_FILE = """\
image_width: 1088
image_height: 1920
camera_name: cam03
camera_matrix:
  rows: 3
  cols: 3
  data: [1681.6, 0, 513.208, 0, 1681.51, 955.005, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.046705, 0.137622, -0.000542, -0.000517, 0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [1681.6, 0, 513.208, 0, 0, 1681.51, 955.005, 0, 0, 0, 1, 0]
"""


@pytest.fixture()
def ros_file(tmp_path):
    path = tmp_path / "cam03.yaml"
    path.write_text(ROS_FILE)
    return path


def test_reads_ros_layout_and_takes_pose_from_rig(ros_file):
    info = load_camera_info_yaml(ros_file)
    assert (info["width"], info["height"], info["camera_name"]) == (1088, 1920, "cam03")
    assert info["k"][2] == 513.208 and len(info["p"]) == 12
    pose_rig = load_shipped_rig("pose2sim_single")
    camera = camera_from_camera_info_yaml(ros_file, pose_rig=pose_rig)
    assert np.array_equal(camera.R, pose_rig["cam03"].R) and np.array_equal(camera.t, pose_rig["cam03"].t)
    assert camera.frame_id == pose_rig["cam03"].frame_id
    # Same camera as the shipped one, up to the 3-decimal K above.
    point = np.array([0.2, -0.1, 1.0])
    np.testing.assert_allclose(camera.project(point), pose_rig["cam03"].project(point), atol=0.01)
    # Through load_rig: the pose comes from a rig path (or object) or from R, t.
    by_path = load_rig(ros_file, pose_rig=str(shipped_rig_path("pose2sim_single")))
    assert by_path.names == ["cam03"]
    given = load_rig(ros_file, R=np.eye(3), t=[0, 0, 3.0])
    np.testing.assert_allclose(given[0].project(np.zeros(3)), [513.208, 955.005])


def test_pose_errors(ros_file):
    with pytest.raises(MvposeError, match="has no world pose"):
        load_rig(ros_file)
    with pytest.raises(MvposeError, match="camera 'cam03' is not in the pose rig"):
        load_rig(ros_file, pose_rig=load_shipped_rig("h36m_S1"))
    with pytest.raises(MvposeError, match="not both"):
        camera_from_camera_info_yaml(ros_file, R=np.eye(3), t=np.zeros(3), pose_rig=load_shipped_rig("pose2sim_single"))


def test_folder_export_and_import_round_trip(tmp_path):
    rig = load_shipped_rig("h36m_S9")
    written = save_rig(rig, tmp_path / "infos", format="camera_info")
    assert [p.name for p in written] == [f"{name}.yaml" for name in rig.names]
    data = yaml.safe_load(written[0].read_text())
    assert data["camera_name"] == "54138969" and data["distortion_model"] == "h36m"
    assert data["camera_matrix"] == {"rows": 3, "cols": 3, "data": rig[0].K.ravel().tolist()}
    assert "data: [" in written[0].read_text()  # flow lists, as camera_calibration_parsers writes
    back = load_rig(tmp_path / "infos", pose_rig=rig)
    for a, b in zip(rig, back):
        for field in ("K", "R", "t", "dist"):
            assert np.array_equal(getattr(a, field), getattr(b, field))
        assert (a.dist_model, a.width, a.height, a.frame_id) == (b.dist_model, b.width, b.height, b.frame_id)
    with pytest.raises(MvposeError, match="needs pose_rig"):
        load_rig(tmp_path / "infos")
    written[2].unlink()
    with pytest.raises(MvposeError, match="no file '58860488.yaml'"):
        load_rig(tmp_path / "infos", pose_rig=rig)


def test_no_distortion_camera_is_written_as_zero_plumb_bob(tmp_path):
    camera = replace(load_shipped_rig("h36m_S1")[0], dist_model="none", dist=np.zeros(0))
    data = yaml.safe_load(camera_info_yaml_text(camera))
    assert data["distortion_model"] == "plumb_bob" and data["distortion_coefficients"]["data"] == [0.0] * 5


@pytest.mark.parametrize("edit, pattern", [
    (("rows: 3\n  cols: 3\n  data: [1681.6", "rows: 2\n  cols: 3\n  data: [1681.6"), r"'camera_matrix' must be 3x3"),
    (("data: [1681.6, 0, 513.208, 0, 1681.51, 955.005, 0, 0, 1]", "data: [1681.6, 0, 513.208]"),
     r"camera_matrix'.data must hold rows\*cols = 9"),
    (("distortion_model: plumb_bob", "distortion_model: equidistant"), "'distortion_model' 'equidistant'"),
    (("image_height: 1920\n", ""), "missing field 'image_height'"),
    (("image_width: 1088", "image_width: wide"), "'image_width' must be an integer"),
    (("data: [1, 0, 0, 0, 1, 0, 0, 0, 1]", "data: [1, 0, 0, 0, 1, 0, 0, x, 1]"), "rectification_matrix'.data"),
])
def test_malformed_files(ros_file, edit, pattern):
    ros_file.write_text(ROS_FILE.replace(*edit))
    with pytest.raises(MvposeError, match=pattern) as info:
        load_rig(ros_file, R=np.eye(3), t=np.zeros(3))
    assert str(ros_file) in str(info.value)
