"""Camera and CameraRig against the real Human3.6M calibration and against OpenCV."""

import dataclasses
import json

import cv2
import numpy as np
import pytest

from mvpose_ros.core.geometry.camera import Camera, CameraRig, quaternion_to_rotation, rotation_to_quaternion
from mvpose_ros.errors import MvposeError

#: World points (metres) behind the sanity-check names in h36m_cameras.json.
SANITY_POINTS = {
    "origin_1m": (0.0, 0.0, 1.0),
    "plus_x_0.5m": (0.5, 0.0, 1.0),
    "minus_y_0.5m": (0.0, -0.5, 1.0),
    "floor": (0.0, 0.0, 0.0),
    "head_1.8m": (0.0, 0.0, 1.8),
}


def h36m_json(shared_dir):
    return json.loads((shared_dir / "data" / "cameras" / "h36m_cameras.json").read_text())


def h36m_camera(data, subject, serial, model="h36m"):
    i, e = data["intrinsics"][serial], data["extrinsics"][subject][serial]
    dist = [i["k1"], i["k2"], i["k3"], i["p1"], i["p2"]] if model == "h36m" else i["dist_opencv_order_k1k2p1p2k3"]
    return Camera(K=i["K"], R=e["R_world_to_cam"], t=np.array(e["t_world_to_cam_mm"]) / 1000.0,
                  width=i["width"], height=i["height"], dist=dist, dist_model=model, name=serial)


def random_camera(rng, dist_model="plumb_bob"):
    angles = rng.uniform(-np.pi, np.pi, 3)
    R, _ = cv2.Rodrigues(angles)
    dist = {"plumb_bob": rng.normal(0, [0.1, 0.05, 0.001, 0.001, 0.01]),
            "h36m": rng.normal(0, [0.1, 0.05, 0.01, 0.001, 0.001]), "none": []}[dist_model]
    K = [[900 + rng.uniform(0, 200), 0, 500], [0, 950, 480], [0, 0, 1]]
    return Camera(K=K, R=R, t=rng.normal(0, 1, 3) + [0, 0, 5], width=1000, height=960,
                  dist=dist, dist_model=dist_model)


def test_h36m_projection_matches_dataset_sanity_values(shared_dir):
    data = h36m_json(shared_dir)
    checked = 0
    for subject, cams in data["sanity_check"]["projections_h36m_model"].items():
        for serial, points in cams.items():
            cam = h36m_camera(data, subject, serial)
            for name, expected in points.items():
                uv, depth = cam.project(np.array(SANITY_POINTS[name]), return_depth=True)
                np.testing.assert_allclose(uv, expected["uv_px"], atol=0.006)
                np.testing.assert_allclose(depth * 1000, expected["depth_mm"], atol=0.06)
                assert bool(cam.in_image(uv)) == expected["inside_image"]
                checked += 1
    assert checked >= 7 * 4 * 5


def test_plumb_bob_matches_opencv_projectpoints():
    rng = np.random.default_rng(0)
    for _ in range(5):
        cam = random_camera(rng)
        points = rng.normal(0, 0.7, (200, 3))
        rvec, _ = cv2.Rodrigues(cam.R)
        expected, _ = cv2.projectPoints(points, rvec, cam.t, cam.K, cam.dist)
        np.testing.assert_allclose(cam.project(points), expected[:, 0], atol=1e-6)


@pytest.mark.parametrize("model", ["plumb_bob", "h36m", "none"])
def test_undistort_and_rays_round_trip(model):
    rng = np.random.default_rng(1)
    cam = random_camera(rng, model)
    points = rng.normal(0, 0.7, (500, 3))
    uv = cam.project(points)
    pinhole = Camera(K=cam.K, R=cam.R, t=cam.t, width=cam.width, height=cam.height)
    np.testing.assert_allclose(cam.undistort_points(uv), pinhole.project(points), atol=1e-6)
    origin, dirs = cam.rays(uv)
    distance = np.linalg.norm(points - origin, axis=-1, keepdims=True)
    np.testing.assert_allclose(origin + dirs * distance, points, atol=1e-8)


def test_undistort_matches_opencv():
    rng = np.random.default_rng(2)
    cam = random_camera(rng)
    uv = rng.uniform([100, 100], [900, 860], (300, 2))
    expected = cv2.undistortPoints(uv[:, None], cam.K, cam.dist, P=cam.K)[:, 0]
    np.testing.assert_allclose(cam.undistort_points(uv), expected, atol=1e-3)


def test_nan_and_behind_camera_give_nan():
    cam = random_camera(np.random.default_rng(3))
    assert np.isnan(cam.project(np.full((4, 3), np.nan))).all()
    behind = cam.camera_to_world(np.array([[0.1, 0.2, -1.0], [0.0, 0.0, 0.0]]))
    assert np.isnan(cam.project(behind)).all()


def test_batched_shapes_are_kept():
    cams = [random_camera(np.random.default_rng(s)) for s in range(3)]
    rig = CameraRig(tuple(dataclasses.replace(c, name=f"cam_{i}") for i, c in enumerate(cams)))
    points = np.random.default_rng(4).normal(0, 0.5, (7, 17, 3))
    uv = rig.project(points)
    assert uv.shape == (3, 7, 17, 2)
    np.testing.assert_allclose(uv[1], rig[1].project(points))


@pytest.mark.parametrize("scale", [1.0, -2.5])
def test_from_projection_matrix_recovers_k_r_t(scale):
    cam = random_camera(np.random.default_rng(5), "none")
    again = Camera.from_projection_matrix(scale * cam.projection_matrix, cam.width, cam.height)
    np.testing.assert_allclose(again.K, cam.K, atol=1e-8)
    np.testing.assert_allclose(again.R, cam.R, atol=1e-10)
    np.testing.assert_allclose(again.t, cam.t, atol=1e-10)


def test_scaled_camera_matches_resized_pixels():
    rng = np.random.default_rng(6)
    cam = random_camera(rng)
    small = cam.scaled(0.25)
    points = rng.normal(0, 0.5, (50, 3))
    expected = (cam.project(points) + 0.5) * 0.25 - 0.5
    np.testing.assert_allclose(small.project(points), expected, atol=1e-9)
    assert (small.width, small.height) == (250, 240)


def test_camera_info_round_trip():
    cam = random_camera(np.random.default_rng(7))
    info = cam.to_camera_info()
    assert info["distortion_model"] == "plumb_bob" and len(info["d"]) == 5 and len(info["p"]) == 12
    again = Camera.from_camera_info(info, cam.R, cam.t, name=cam.name)
    np.testing.assert_allclose(again.project([0.1, 0.2, 0.3]), cam.project([0.1, 0.2, 0.3]))
    assert again.frame_id == cam.frame_id


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [("k", [0.0] * 9, "field 'k'"), ("d", [0.1, 0.2], "field 'd'"), ("k", [np.nan] * 9, "field 'k'"),
     ("distortion_model", "fisheye9", "distortion_model")],
)
def test_bad_camera_info_names_field_and_source(field, value, message):
    info = random_camera(np.random.default_rng(8)).to_camera_info()
    info[field] = value
    with pytest.raises(MvposeError, match=message) as err:
        Camera.from_camera_info(info, np.eye(3), np.zeros(3), source="/cam_0/camera_info")
    assert "/cam_0/camera_info" in str(err.value)


def test_invalid_fields_raise_named_errors():
    good = dict(K=np.eye(3), R=np.eye(3), t=np.zeros(3), width=10, height=10)
    with pytest.raises(MvposeError, match="'R'"):
        Camera(**{**good, "R": np.diag([1.0, 1.0, 2.0])})
    with pytest.raises(MvposeError, match="'t'"):
        Camera(**{**good, "t": [1.0, 2.0]})
    with pytest.raises(MvposeError, match="'dist'"):
        Camera(**good, dist=[0.1, 0.2, 0.3], dist_model="h36m")
    with pytest.raises(MvposeError, match="image size"):
        Camera(**{**good, "width": 0})
    with pytest.raises(MvposeError, match="duplicate"):
        CameraRig((Camera(**good), Camera(**good)))
    with pytest.raises(MvposeError, match="no camera named"):
        CameraRig((Camera(**good),))["nope"]


def test_pose_in_world_round_trip_and_quaternions():
    rng = np.random.default_rng(9)
    for _ in range(20):
        cam = random_camera(rng)
        centre, quat = cam.pose_in_world()
        np.testing.assert_allclose(centre, cam.center)
        np.testing.assert_allclose(quaternion_to_rotation(quat), cam.R.T, atol=1e-12)
        again = Camera.from_pose_in_world(centre, quat, K=cam.K, width=cam.width, height=cam.height)
        np.testing.assert_allclose(again.t, cam.t, atol=1e-10)
    for R in (np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])):
        np.testing.assert_allclose(quaternion_to_rotation(rotation_to_quaternion(R)), R, atol=1e-12)


def test_far_outside_field_of_view_is_nan_not_folded_back(shared_dir):
    cam = h36m_camera(h36m_json(shared_dir), "S11", "54138969")
    # Millimetre-sized coordinates mistaken for metres: far outside the view, must not land in the image.
    far = np.array([[1200.0, -300.0, 900.0], [-2000.0, 4000.0, 1500.0]])
    assert np.isnan(cam.project(far)).all()
    near = cam.project(np.array([0.0, 0.0, 1.0]))
    assert np.isfinite(near).all() and bool(cam.in_image(near))


def test_rational_coefficients_are_refused():
    good = dict(K=np.eye(3), R=np.eye(3), t=np.zeros(3), width=10, height=10, dist_model="plumb_bob")
    assert Camera(**good, dist=[0.1, 0, 0, 0, 0, 0, 0, 0]).dist.size == 5
    with pytest.raises(MvposeError, match="'dist'"):
        Camera(**good, dist=[0.1, 0, 0, 0, 0, 0.2, 0, 0])


def test_rig_projection_equals_per_camera_projection_for_mixed_models():
    rng = np.random.default_rng(10)
    cams = [dataclasses.replace(random_camera(rng, model), name=f"cam_{i}")
            for i, model in enumerate(["plumb_bob", "h36m", "none", "plumb_bob", "h36m"])]
    rig = CameraRig(tuple(cams))
    points = rng.normal(0, 0.8, (6, 17, 3))
    points[0, 3] = np.nan
    points[1, 2] = cams[0].camera_to_world(np.array([0.0, 0.0, -1.0]))  # behind camera 0
    points[2, 5] = cams[1].camera_to_world(np.array([40.0, -30.0, 1.0]))  # far outside camera 1's view
    expected = np.stack([c.project(points) for c in cams])
    np.testing.assert_allclose(rig.project(points), expected, atol=1e-9)
    assert np.isnan(rig.project(points)[0, 1, 2]).all() and np.isnan(rig.project(points)[1, 2, 5]).all()
    np.testing.assert_allclose(rig.project(points[0, 0]), expected[:, 0, 0], atol=1e-9)


def test_rig_undistortion_equals_per_camera_undistortion_for_mixed_models():
    rng = np.random.default_rng(12)
    cams = [dataclasses.replace(random_camera(rng, model), name=f"cam_{i}")
            for i, model in enumerate(["plumb_bob", "h36m", "none", "h36m"])]
    rig = CameraRig(tuple(cams))
    uv = rng.uniform(0, 600, (4, 3, 11, 2))
    uv[2, 1, 4] = np.nan
    expected = np.stack([c.undistort_points(uv[v]) for v, c in enumerate(cams)])
    # The same fixed-point iterations; a batch stops when all its points have converged, so the rig's
    # batch may run an iteration or two more than one camera's: equal to far below a pixel.
    np.testing.assert_allclose(rig.undistort_points(uv), expected, rtol=0, atol=1e-9)
    assert np.array_equal(np.isnan(rig.undistort_points(uv)), np.isnan(expected))
    with pytest.raises(MvposeError, match="points of 3 views for a rig of 4 cameras"):
        rig.undistort_points(uv[:3])
