"""load_rig / save_rig dispatch: extensions, content sniffing, options, clear errors."""

import json

import numpy as np
import pytest

from mvpose_ros.core.calibration import (
    change_world,
    detect_format,
    load_rig,
    load_shipped_rig,
    save_rig,
    shipped_rig_path,
    with_image_sizes,
)
from mvpose_ros.core.geometry.camera import quaternion_to_rotation
from mvpose_ros.errors import MvposeError


def test_detects_every_format(tmp_path, shared_dir):
    rig = load_shipped_rig("pose2sim_single")
    save_rig(rig, tmp_path / "rig.yml")
    save_rig(rig, tmp_path / "calib.toml")
    save_rig(rig, tmp_path / "infos", format="camera_info")
    qca = (shared_dir / "data/video/pose2sim_single/Calib.qca.txt").read_text()
    (tmp_path / "calib.xml").write_text(qca)
    (tmp_path / "qualisys_export.txt").write_text(qca)  # no telling extension: sniffed from content
    (tmp_path / "tc.dat").write_text("1 1\n0 1079 0 1919\n1000 1000 960 540\n-0.1\n1 0 0\n0 1 0\n0 0 1\n0 0 3\n")
    expected = {
        "rig.yml": "rig", "calib.toml": "toml", "infos": "camera_info", "infos/cam01.yaml": "camera_info",
        "calib.xml": "qualisys", "qualisys_export.txt": "qualisys", "tc.dat": "totalcapture",
    }
    for name, fmt in expected.items():
        assert detect_format(tmp_path / name) == fmt, name
    assert detect_format(shared_dir / "data/cameras/h36m_cameras.json") == "h36m"
    assert detect_format(shared_dir / "data/video/pose2sim_single/Calib.qca.txt") == "qualisys"
    assert detect_format(shipped_rig_path("h36m_S9")) == "rig"
    assert load_rig(tmp_path / "tc.dat").names == ["cam1"]
    assert load_rig(tmp_path / "qualisys_export.txt").names == rig.names


def test_clear_errors(tmp_path):
    with pytest.raises(MvposeError, match=r"'.*nothing\.yaml' does not exist"):
        load_rig(tmp_path / "nothing.yaml")
    odd = tmp_path / "calib.bin"
    odd.write_text("hello\n")
    with pytest.raises(MvposeError, match=r"unknown calibration format \(extension '\.bin'\).*\.cal Total Capture"):
        load_rig(odd)
    plain = tmp_path / "other.yaml"
    plain.write_text("a: 1\n")
    with pytest.raises(MvposeError, match="neither a rig file"):
        load_rig(plain)
    other_json = tmp_path / "cameras.json"
    other_json.write_text(json.dumps({"cameras": []}))
    with pytest.raises(MvposeError, match="not a Human3.6M calibration"):
        load_rig(other_json)
    with pytest.raises(MvposeError, match=r"option\(s\) subject do not apply to format 'rig'"):
        load_rig(shipped_rig_path("h36m_S9"), subject="S9")
    with pytest.raises(MvposeError, match="unknown calibration format 'vicon'"):
        load_rig(shipped_rig_path("h36m_S9"), format="vicon")
    binary = tmp_path / "rig.yaml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(MvposeError, match="not UTF-8 text"):
        load_rig(binary)
    rig = load_shipped_rig("h36m_S9")
    with pytest.raises(MvposeError, match="cannot tell the output format"):
        save_rig(rig, tmp_path / "rig.json")
    with pytest.raises(MvposeError, match="unknown output format 'xml'"):
        save_rig(rig, tmp_path / "rig.xml", format="xml")
    (tmp_path / "file").write_text("x")
    with pytest.raises(MvposeError, match="exists and is not a folder"):
        save_rig(rig, tmp_path / "file", format="camera_info")


def test_change_world_keeps_pixels():
    rig = load_shipped_rig("h36m_S11")
    A = quaternion_to_rotation([0.1, -0.3, 0.2, 0.9])
    b = np.array([0.5, -1.0, 2.0])
    moved = change_world(rig, A, b, world_frame="lab")
    points = np.random.default_rng(2).uniform(-1, 1, size=(20, 3)) + [0, 0, 1]
    np.testing.assert_allclose(moved.project(points @ A.T + b), rig.project(points), atol=1e-9)
    np.testing.assert_allclose(moved[0].center, A @ rig[0].center + b, atol=1e-12)
    assert moved.world_frame == "lab"
    with pytest.raises(MvposeError, match="R_new_from_old"):
        change_world(rig, 2 * np.eye(3))


def test_with_image_sizes():
    rig = load_shipped_rig("pose2sim_single")
    resized = with_image_sizes(rig, {"cam03": (1080, 1920)})
    assert (resized["cam03"].width, resized["cam04"].width) == (1080, 1088)
    assert np.array_equal(resized["cam03"].K, rig["cam03"].K)
    with pytest.raises(MvposeError, match="unknown camera"):
        with_image_sizes(rig, {"cam9": (10, 10)})
