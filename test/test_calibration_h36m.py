"""Human3.6M calibration reader against the json's own sanity values and real mocap."""

import json

import numpy as np
import pytest

from mvpose_ros.core.calibration import load_rig, load_shipped_rig
from mvpose_ros.core.calibration.h36m import H36M_CAMERAS, h36m_subjects, load_h36m
from mvpose_ros.core.skeleton import H36M17
from mvpose_ros.errors import MvposeError

#: The json's sanity_check block names its test points but does not list them; their depths pin
#: them down (e.g. S1/54138969: floor depth = t_z, origin_1m = t_z + 1000 R[2, 2]): in metres,
SANITY_POINTS = {
    "origin_1m": [0.0, 0.0, 1.0],
    "plus_x_0.5m": [0.5, 0.0, 1.0],
    "minus_y_0.5m": [0.0, -0.5, 1.0],
    "floor": [0.0, 0.0, 0.0],
    "head_1.8m": [0.0, 0.0, 1.8],
}


@pytest.fixture(scope="module")
def h36m_json(shared_dir):
    return shared_dir / "data/cameras/h36m_cameras.json"


def test_projection_matches_sanity_check_block(h36m_json):
    data = json.loads(h36m_json.read_text())
    checks = data["sanity_check"]["projections_h36m_model"]
    assert set(checks) == {"S1", "S5", "S6", "S7", "S8", "S9", "S11"}
    n = 0
    for subject, per_camera in checks.items():
        rig = load_rig(h36m_json, subject=subject)
        assert rig.names == list(H36M_CAMERAS)
        for serial, points in per_camera.items():
            for label, expected in points.items():
                uv, depth = rig[serial].project(np.array(SANITY_POINTS[label]), return_depth=True)
                # The json rounds pixels to 0.01 and depths to 0.1 mm.
                np.testing.assert_allclose(uv, expected["uv_px"], atol=0.0051, err_msg=f"{subject} {serial} {label}")
                assert abs(depth * 1000 - expected["depth_mm"]) <= 0.051
                assert bool(rig[serial].in_image(uv)) == expected["inside_image"]
                n += 1
    assert n == 7 * 4 * 5


def test_opencv_approximation_stays_within_the_json_bound(h36m_json):
    data = json.loads(h36m_json.read_text())
    bound = data["sanity_check"]["max_px_diff_h36m_vs_opencv_distortion_model_on_test_points"]
    worst = 0.0
    for subject in data["sanity_check"]["projections_h36m_model"]:
        exact = load_h36m(h36m_json, subject, distortion="h36m")
        approx = load_h36m(h36m_json, subject, distortion="plumb_bob")
        assert all(c.dist_model == "plumb_bob" for c in approx)
        points = np.array(list(SANITY_POINTS.values()))
        worst = max(worst, float(np.abs(exact.project(points) - approx.project(points)).max()))
    assert 0.01 < worst <= bound + 1e-3
    plain = load_h36m(h36m_json, "S9", distortion="none")
    assert all(c.dist_model == "none" for c in plain)


def test_units_and_centres(h36m_json):
    data = json.loads(h36m_json.read_text())
    rig = load_h36m(h36m_json, "S11")
    for camera in rig:
        centre_mm = data["extrinsics"]["S11"][camera.name]["C_world_mm"]
        np.testing.assert_allclose(camera.center * 1000, centre_mm, atol=1e-6)
        intr = data["intrinsics"][camera.name]
        assert (camera.width, camera.height) == (intr["width"], intr["height"])
    assert h36m_subjects(h36m_json)[:2] == ["S1", "S2"]


def test_errors(h36m_json, tmp_path):
    with pytest.raises(MvposeError, match="no subject 'S12'"):
        load_h36m(h36m_json, "S12")
    with pytest.raises(MvposeError, match="distortion"):
        load_h36m(h36m_json, "S1", distortion="fisheye")
    data = json.loads(h36m_json.read_text())
    data["extrinsics"]["S9"]["58860488"]["t_world_to_cam_mm"][0] += 50.0
    broken = tmp_path / "h36m.json"
    broken.write_text(json.dumps(data))
    with pytest.raises(MvposeError, match=r"subject 'S9' camera '58860488'.*disagree by 50"):
        load_h36m(broken, "S9")
    del data["intrinsics"]["60457274"]["K"]
    broken.write_text(json.dumps(data))
    with pytest.raises(MvposeError, match=r"intrinsics of camera '60457274': missing field 'K'"):
        load_h36m(broken, "S1")
    data["conventions"]["world_frame"] = "metres"
    broken.write_text(json.dumps(data))
    with pytest.raises(MvposeError, match="conventions"):
        load_h36m(broken, "S1")
    broken.write_text(json.dumps(data)[:500])
    with pytest.raises(MvposeError, match="not valid JSON"):
        load_h36m(broken, "S1")


def test_real_mocap_lands_in_every_image_upright(shared_dir):
    """Acceptance (a): real S11 walking through the real S11 cameras (shipped rig, no ../shared for the rig)."""
    joints = np.load(shared_dir / "data/mocap/h36m_S11_walking_1.npz")["joints_3d_mm"].astype(np.float64) / 1000.0
    rig = load_shipped_rig("h36m_S11")
    uv = rig.project(joints)  # (V, F, J, 2)
    assert uv.shape == (4,) + joints.shape[:2] + (2,)
    for camera, pixels in zip(rig, uv):
        assert camera.in_image(pixels).all(), camera.name
    # Upright cameras: the head is above both ankles in every view and frame.
    head, ankles = H36M17.index("head"), [H36M17.index("r_ankle"), H36M17.index("l_ankle")]
    assert (uv[:, :, head, 1][..., None] < uv[:, :, ankles, 1]).all()
    # Metric scale: a ~1.6 m person 3.5-7 m from f ~ 1145 px cameras spans ~260-560 px vertically.
    span = np.nanmax(uv[..., 1], axis=-1) - np.nanmin(uv[..., 1], axis=-1)
    assert 200 < span.min() and span.max() < 700
