"""Triangulation: exactness on real H36M cameras and motion, missing views, weights, outlier rejection."""

from __future__ import annotations

from itertools import combinations
from pathlib import Path

import numpy as np
import pytest

from mvpose_ros.core.calibration.h36m import load_h36m
from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.core.geometry.triangulation import (
    DEFAULT_THRESHOLD_PX,
    refine_points,
    reprojection_errors,
    triangulate,
    triangulate_dlt,
    triangulate_robust,
)
from mvpose_ros.errors import MvposeError

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
H36M_CAMERAS = SHARED / "data" / "cameras" / "h36m_cameras.json"
H36M_CLIPS = sorted((SHARED / "data" / "mocap").glob("h36m_*.npz"))
# H36M17 indices of right-side joints and their left partners (hip, knee, ankle, shoulder, elbow, wrist).
RIGHT, LEFT = [1, 2, 3, 14, 15, 16], [4, 5, 6, 11, 12, 13]

pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")


def h36m_rig(subject: str = "S11") -> CameraRig:
    """The 4 real H36M cameras of one subject (h36m distortion model), metres."""
    if not H36M_CAMERAS.is_file():
        pytest.skip(f"H36M calibration not found at {H36M_CAMERAS} (../shared is missing)")
    return load_h36m(H36M_CAMERAS, subject=subject)


@pytest.fixture(scope="module")
def rig() -> CameraRig:
    return h36m_rig("S11")


@pytest.fixture(scope="module")
def poses() -> np.ndarray:
    """(F, 17, 3) metres: every 7th frame of each shared H36M clip."""
    if not H36M_CLIPS:
        pytest.skip(f"no H36M mocap clips under {SHARED / 'data' / 'mocap'} (../shared is missing)")
    return np.concatenate([np.load(path)["joints_3d_mm"][::7] / 1000.0 for path in H36M_CLIPS])


def observe(rig: CameraRig, points: np.ndarray) -> np.ndarray:
    """(..., N, 3) world points -> (..., V, N, 2) observed (distorted) pixels."""
    return np.moveaxis(rig.project(points), 0, -3)


def error_mm(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    return np.linalg.norm(estimate - truth, axis=-1) * 1000.0


def look_at(centre: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera (R, t) of a camera at ``centre`` looking at ``target``, world Z up, image y down."""
    z = (target - centre) / np.linalg.norm(target - centre)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])
    return R, -R @ centre


def ring_rig(views: int, radius: float = 4.0, dist_model: str = "plumb_bob") -> CameraRig:
    """Synthetic cameras on a ring around the origin, with OpenCV distortion: needs no shared data."""
    cameras = []
    for i, angle in enumerate(np.linspace(0, 2 * np.pi, views, endpoint=False)):
        centre = np.array([radius * np.cos(angle), radius * np.sin(angle), 1.5 + 0.3 * i])
        R, t = look_at(centre, np.array([0.0, 0.0, 1.0]))
        K = [[900.0 + 40 * i, 0, 640.0 + 5 * i], [0, 905.0 + 40 * i, 360.0 - 3 * i], [0, 0, 1]]
        dist = [-0.25, 0.08, 0.001, -0.0005, -0.01] if dist_model == "plumb_bob" else []
        cameras.append(Camera(K=K, R=R, t=t, width=1280, height=720, dist=dist, dist_model=dist_model,
                              name=f"ring{i}"))
    return CameraRig(tuple(cameras))


# ------------------------------------------------------------------ no shared data needed
def test_synthetic_ring_recovers_points_exactly() -> None:
    rng = np.random.default_rng(0)
    rig = ring_rig(5)
    points = rng.uniform([-1, -1, 0], [1, 1, 2], size=(3, 40, 3))  # (F, N, 3)
    uv = observe(rig, points)
    assert np.all(np.isfinite(uv))
    estimate = triangulate(uv, rig)
    assert estimate.shape == (3, 40, 3)
    assert error_mm(estimate, points).max() < 1e-3
    # Distortion matters: DLT on the raw distorted pixels is visibly wrong.
    assert error_mm(triangulate_dlt(uv, rig.projection_matrices), points).mean() > 5.0


def test_dlt_is_exact_for_pinhole_projections_and_any_projection_scale() -> None:
    rng = np.random.default_rng(1)
    rig = ring_rig(3, dist_model="none")
    points = rng.uniform(-1, 1, size=(50, 3)) + [0, 0, 1]
    uv = observe(rig, points)
    P = rig.projection_matrices * np.array([3.0, -0.01, 250.0])[:, None, None]  # P is defined up to scale
    assert error_mm(triangulate_dlt(uv, P), points).max() < 1e-6


def test_nan_and_zero_confidence_views_drop_out() -> None:
    rng = np.random.default_rng(2)
    rig = ring_rig(4)
    points = rng.uniform(-1, 1, size=(30, 3)) + [0, 0, 1]
    uv = observe(rig, points)
    uv[1, :10] = np.nan  # points 0-9 seen by views 0, 2, 3
    uv[[0, 2, 3], 20:] = np.nan  # points 20-29 seen by view 1 only
    conf = np.ones(uv.shape[:-1])
    conf[3, 10:20] = 0.0  # points 10-19: view 3 switched off by its confidence...
    uv[3, 10:20] += 300.0  # ...so its garbage must not matter
    estimate = triangulate(uv, rig, conf)
    assert error_mm(estimate[:20], points[:20]).max() < 1e-3
    assert np.all(np.isnan(estimate[20:]))
    three = triangulate(uv, rig, conf, min_views=3)
    assert error_mm(three[:10], points[:10]).max() < 1e-3
    assert np.all(np.isnan(three[20:]))
    assert np.all(np.isfinite(three[10:20]))  # views 0, 1, 2 remain
    assert np.all(np.isnan(triangulate(uv, rig, conf, min_views=4)))


def test_confidence_weighting_favours_reliable_views() -> None:
    rng = np.random.default_rng(3)
    rig = ring_rig(4)
    points = rng.uniform(-1, 1, size=(2000, 3)) + [0, 0, 1]
    uv = observe(rig, points)
    sigma = np.exp(rng.uniform(np.log(0.3), np.log(8.0), size=uv.shape[:-1]))  # per-detection noise, px
    noisy = uv + rng.normal(size=uv.shape) * sigma[..., None]
    plain = error_mm(triangulate(noisy, rig), points).mean()
    weighted = error_mm(triangulate(noisy, rig, 1.0 / sigma), points).mean()
    assert weighted < 0.8 * plain


def test_robust_rejects_a_grossly_wrong_view_synthetic() -> None:
    rng = np.random.default_rng(4)
    rig = ring_rig(4)
    points = rng.uniform(-1, 1, size=(200, 3)) + [0, 0, 1]
    uv = observe(rig, points)
    bad = rng.integers(0, 4, size=200)
    uv[bad, np.arange(200)] += rng.choice([-1.0, 1.0], size=(200, 2)) * 200.0
    estimate, inliers = triangulate_robust(uv, rig)
    assert inliers.shape == (4, 200)
    assert not np.any(inliers[bad, np.arange(200)])
    assert np.count_nonzero(inliers) == 3 * 200
    assert error_mm(estimate, points).max() < 1e-3
    assert error_mm(triangulate(uv, rig), points).mean() > 50.0


def test_reprojection_errors_measure_pixel_offsets() -> None:
    rig = ring_rig(3)
    points = np.array([[0.1, -0.2, 1.0], [0.3, 0.2, 1.4]])
    uv = observe(rig, points)
    assert np.allclose(reprojection_errors(points, uv, rig), 0.0, atol=1e-9)
    uv[2, 1] += [3.0, 4.0]
    uv[0, 0] = np.nan
    errors = reprojection_errors(points, uv, rig)
    assert errors.shape == (3, 2)
    assert errors[2, 1] == pytest.approx(5.0)
    assert np.isnan(errors[0, 0]) and np.allclose(errors[[1, 2], 0], 0.0, atol=1e-9)
    # Leading dims broadcast: one pose against two frames of observations.
    assert reprojection_errors(points, np.stack([uv, uv]), rig).shape == (2, 3, 2)


def test_refinement_lowers_reprojection_error_and_keeps_exact_points() -> None:
    rng = np.random.default_rng(5)
    rig = ring_rig(4)
    points = rng.uniform(-1, 1, size=(500, 3)) + [0, 0, 1]
    uv = observe(rig, points)
    assert error_mm(refine_points(triangulate(uv, rig), uv, rig), points).max() < 1e-3
    noisy = uv + rng.normal(0, 4.0, size=uv.shape)
    dlt = triangulate(noisy, rig)
    refined = refine_points(dlt, noisy, rig, iterations=3)
    before = np.sum(reprojection_errors(dlt, noisy, rig) ** 2, axis=0)
    after = np.sum(reprojection_errors(refined, noisy, rig) ** 2, axis=0)
    assert np.all(after <= before + 1e-9) and after.mean() < before.mean()
    assert np.allclose(triangulate(noisy, rig, refine_iterations=3), refined)
    nan_in = dlt.copy()
    nan_in[0] = np.nan
    assert np.all(np.isnan(refine_points(nan_in, noisy, rig)[0]))


def test_bad_arguments_raise_naming_the_argument() -> None:
    rig = ring_rig(3)
    P = rig.projection_matrices
    uv = np.zeros((3, 5, 2))
    cases = [
        (lambda: triangulate_dlt(np.zeros((3, 5, 3)), P), "points_2d"),
        (lambda: triangulate_dlt(np.zeros((5, 2)), P), "points_2d"),
        (lambda: triangulate_dlt(uv, P[:, :, :3]), "projections"),
        (lambda: triangulate_dlt(uv, P[:2]), "projections"),
        (lambda: triangulate_dlt(np.zeros((4, 3, 5, 2)), np.stack([P] * 3)), "projections"),
        (lambda: triangulate_dlt(uv, P, np.ones((2, 5))), "confidences"),
        (lambda: triangulate_dlt(uv, P, min_views=1), "min_views"),
        (lambda: triangulate(np.zeros((4, 5, 2)), rig), "rig"),
        (lambda: triangulate(uv, P), "rig"),
        (lambda: triangulate_robust(uv, rig, threshold_px=-1.0), "threshold_px"),
        (lambda: reprojection_errors(np.zeros((4, 3)), uv, rig), "points_3d"),
        (lambda: refine_points(np.zeros((5, 3)), uv, rig, iterations=-1), "iterations"),
    ]
    for call, name in cases:
        with pytest.raises(MvposeError, match=name):
            call()


# ------------------------------------------------------------------ real H36M cameras and motion
def test_h36m_four_views_recover_mocap_within_1mm(rig: CameraRig, poses: np.ndarray) -> None:
    uv = observe(rig, poses)  # (F, 4, 17, 2)
    assert np.all(np.isfinite(uv)) and np.all([rig[v].in_image(uv[:, v]).all() for v in range(4)])
    estimate = triangulate(uv, rig)
    assert estimate.shape == poses.shape
    assert error_mm(estimate, poses).max() < 1.0
    robust, inliers = triangulate_robust(uv, rig)
    assert inliers.all() and error_mm(robust, poses).max() < 1.0


def test_h36m_every_view_pair_recovers_mocap_within_1mm(rig: CameraRig, poses: np.ndarray) -> None:
    for pair in combinations(range(4), 2):
        sub = rig.subset(list(pair))
        assert error_mm(triangulate(observe(sub, poses), sub), poses).max() < 1.0, pair


def test_h36m_nan_views(rig: CameraRig, poses: np.ndarray) -> None:
    rng = np.random.default_rng(6)
    uv = observe(rig, poses)
    hidden = rng.random(uv.shape[:-1]) < 0.4  # each detection lost with probability 0.4
    uv[hidden] = np.nan
    seen = np.count_nonzero(~hidden, axis=-2)  # (F, 17)
    estimate = triangulate(uv, rig)
    assert np.all(np.isnan(estimate[seen < 2]))
    assert error_mm(estimate[seen >= 2], poses[seen >= 2]).max() < 1.0
    assert 0 < np.count_nonzero(seen < 2) < seen.size


def test_h36m_per_frame_projections(rig: CameraRig, poses: np.ndarray) -> None:
    """(F, V, 3, 4) projections: each frame has its own world frame (a rig carried around)."""
    rng = np.random.default_rng(7)
    F = len(poses)
    yaw = rng.uniform(-np.pi, np.pi, F)
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros((F, 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    shift = rng.uniform(-3, 3, size=(F, 3))
    # Frame-local points q with world = R q + shift; P_f = P [R | shift] maps local points to pixels.
    local = np.einsum("fji,fnj->fni", R, poses - shift[:, None])
    to_world = np.concatenate([np.concatenate([R, shift[..., None]], axis=-1),
                               np.broadcast_to([0.0, 0.0, 0.0, 1.0], (F, 1, 4))], axis=1)
    P_frame = rig.projection_matrices[None] @ to_world[:, None]  # (F, 4, 3, 4)
    uv = observe(rig, poses)
    ideal = np.stack([cam.undistort_points(uv[:, v]) for v, cam in enumerate(rig)], axis=1)
    estimate = triangulate_dlt(ideal, P_frame)
    assert estimate.shape == poses.shape
    assert error_mm(estimate, local).max() < 1.0
    assert error_mm(triangulate_dlt(ideal, rig.projection_matrices), local).mean() > 100.0


def test_h36m_robust_rejects_a_left_right_swap(rig: CameraRig, poses: np.ndarray) -> None:
    uv = observe(rig, poses)
    swapped = uv.copy()
    swapped[:, 2, RIGHT + LEFT] = uv[:, 2, LEFT + RIGHT]  # view 2's detector swapped the sides
    plain = error_mm(triangulate(swapped, rig)[:, RIGHT + LEFT], poses[:, RIGHT + LEFT])
    assert plain.mean() > 30.0
    estimate, inliers = triangulate_robust(swapped, rig)
    err = error_mm(estimate, poses)
    # A swap is only a gross error where the two sides are far apart in that view: a gap of about twice
    # the 20 px threshold can be spread over all views by least squares and pass as consistent.
    gap = np.linalg.norm(uv[:, 2, RIGHT] - uv[:, 2, LEFT], axis=-1)  # (F, 6) px
    wide = np.concatenate([gap, gap], axis=1) > 3 * DEFAULT_THRESHOLD_PX
    assert wide.mean() > 0.3
    assert not np.any(inliers[:, 2, RIGHT + LEFT][wide])
    assert err[:, RIGHT + LEFT][wide].max() < 1.0
    assert np.median(err) < 1.0 and np.all(inliers[:, :, [0, 7, 8, 9, 10]])


def test_h36m_robust_restores_accuracy_under_noise_and_outliers(rig: CameraRig, poses: np.ndarray) -> None:
    rng = np.random.default_rng(8)
    uv = observe(rig, poses)
    noisy = uv + rng.normal(0, 2.0, uv.shape)
    clean = error_mm(triangulate(noisy, rig), poses).mean()
    outlier = rng.random(uv.shape[:-1]) < 0.1
    offsets = rng.normal(size=uv.shape)
    offsets *= 200.0 / np.linalg.norm(offsets, axis=-1, keepdims=True)
    corrupted = np.where(outlier[..., None], noisy + offsets, noisy)
    plain = error_mm(triangulate(corrupted, rig), poses).mean()
    robust, inliers = triangulate_robust(corrupted, rig, threshold_px=15.0)
    robust_err = error_mm(robust, poses)
    assert plain > 3 * clean
    usable = np.count_nonzero(~outlier, axis=-2) >= 2
    assert np.nanmean(robust_err[usable]) < 1.5 * clean
    assert np.mean(inliers[outlier & usable[:, None]]) < 0.01
    assert np.mean(inliers[~outlier & usable[:, None]]) > 0.95
