"""Where the lens model stops: points far outside the image, behind the camera or not finite give NaN,
never a numpy overflow (every warning is an error here) and never a pixel folded back into the image."""

import dataclasses

import numpy as np
import pytest

from mvpose_ros.core.geometry.camera import MAX_NORMALIZED_RADIUS, Camera, CameraRig

pytestmark = pytest.mark.filterwarnings("error")

K = [[1000.0, 0.0, 500.0], [0.0, 1000.0, 480.0], [0.0, 0.0, 1.0]]
MODELS = {"plumb_bob": [-0.3, 0.12, 0.001, -0.002, 0.03], "h36m": [-0.2, 0.2, -0.01, -0.001, 0.001], "none": []}


def camera(model: str, name: str = "cam") -> Camera:
    return Camera(K=K, R=np.eye(3), t=np.zeros(3), width=1000, height=960, dist=MODELS[model], dist_model=model,
                  name=name)


#: Camera-frame points (the camera sits at the world origin): (point, finite for the pinhole 'none' model).
OUTSIDE = {
    "far off axis": ([1e6, 1e6, 1.0], True),  # normalized radius 1.4e6: a pinhole still images it
    "huge": ([1e200, -1e200, 1.0], False),
    "just in front": ([1.0, 1.0, 1e-300], False),  # x / z would overflow
    "behind": ([0.3, -0.2, -1.0], False),
    "on the camera plane": ([1.0, 1.0, 0.0], False),
    "infinite": ([np.inf, 0.0, 1.0], False),
    "nan": ([np.nan, 0.0, 1.0], False),
}


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("case", OUTSIDE)
def test_projection_outside_the_model_is_nan_without_warnings(model, case):
    point, pinhole_finite = OUTSIDE[case]
    cam = camera(model)
    uv = cam.project(np.array([point, [0.1, 0.05, 2.0]]))
    assert np.isfinite(uv[1]).all()  # an ordinary point of the same batch is untouched
    if model == "none" and pinhole_finite:
        assert np.isfinite(uv[0]).all() and not cam.in_image(uv[0])
    else:
        assert np.isnan(uv[0]).all()
    rig = CameraRig((cam, dataclasses.replace(camera("plumb_bob"), name="other")))
    np.testing.assert_array_equal(rig.project(np.array([point]))[0], uv[:1])


@pytest.mark.parametrize("model", ["plumb_bob", "h36m"])
def test_distortion_beyond_the_model_radius_is_nan(model):
    cam = camera(model)
    xy = np.array([[2 * MAX_NORMALIZED_RADIUS, 0.0], [1e300, 1e300], [np.inf, 1.0], [0.1, -0.2],
                   [MAX_NORMALIZED_RADIUS / 10, 0.0]])
    out = cam.distort(xy)
    assert np.isnan(out[:3]).all()
    assert np.isfinite(out[3:]).all()  # the polynomial itself, however far, below the bound


@pytest.mark.parametrize("model", ["plumb_bob", "h36m"])
def test_undistortion_that_diverges_is_nan(model):
    cam = camera(model)
    rig = CameraRig((cam,))
    uv = np.array([[1e9, 1e9], [-1e250, 3.0], [np.inf, 0.0], [520.0, 470.0]])
    ideal = cam.undistort_points(uv)
    assert np.isnan(ideal[:3]).all()
    assert np.isfinite(ideal[3]).all()
    np.testing.assert_allclose(cam.normalized_to_pixels(cam.distort(cam.pixels_to_normalized(ideal[3]))), uv[3],
                               atol=1e-6)
    np.testing.assert_array_equal(rig.undistort_points(uv[None])[0], ideal)
    origin, rays = cam.rays(uv)
    assert np.isnan(rays[:3]).all() and np.isfinite(rays[3]).all()


def test_pixels_inside_the_image_keep_their_values():
    """The bound only removes what overflowed before: the image and well beyond it are unchanged."""
    cam = camera("plumb_bob")
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(-2, 2, (200, 2)), rng.uniform(0.5, 6, 200)])
    xy = points[:, :2] / points[:, 2:]
    k1, k2, p1, p2, k3 = MODELS["plumb_bob"]
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    expected = np.stack([x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                         y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y], axis=-1)
    np.testing.assert_allclose(cam.distort(xy), expected, rtol=1e-12)
    inside = np.linalg.norm(xy, axis=-1) <= cam._valid_radius
    uv = cam.project(points)
    assert np.array_equal(np.isfinite(uv).all(axis=-1), inside)
    np.testing.assert_allclose(uv[inside], cam.normalized_to_pixels(expected[inside]), rtol=1e-12)
