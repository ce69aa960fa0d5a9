"""The RPSM's per-joint std (``core.pose3d.uncertainty``) on hand-made peaks through the real H36M cameras."""

import numpy as np
import pytest

from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.heatmaps.maps import apply_affine, crop_affine, render_gaussians
from mvpose_ros.core.heatmaps.peaks import MapPeaks
from mvpose_ros.core.heatmaps.views import HeatmapViews
from mvpose_ros.core.pose3d.limb_online import LimbTracker
from mvpose_ros.core.pose3d.limb_priors import LimbPriors
from mvpose_ros.core.pose3d.peak_unary import PeakUnary
from mvpose_ros.core.pose3d.pictorial import estimate_psm
from mvpose_ros.core.pose3d.uncertainty import PARTS, joint_std, view_residuals
from mvpose_ros.core.skeleton import H36M17
from mvpose_ros.io.synthetic import load_motion

WRISTS = [13, 16]


@pytest.fixture(scope="module")
def scene():
    """Real H36M S9 cameras, real S11 motion, 64 px crops: (rig, poses (F, J, 3) m, affines, truth (F, V, J, 2) px)."""
    rig = load_shipped_rig("h36m_S9")
    poses = load_motion("builtin").joints[::31][:12]
    uv = np.moveaxis(rig.project(poses), 0, 1)
    lo, hi = uv.min(axis=2), uv.max(axis=2)
    affine = crop_affine((lo + hi) / 2, 1.25 * np.max(hi - lo, axis=-1), (64, 64))
    return rig, poses, affine, apply_affine(affine, uv)


def _unary(peak_uv: np.ndarray, usable: np.ndarray | None = None, noise: float = 0.3) -> PeakUnary:
    """A ``PeakUnary`` of one peak per map (height 1, sigma 2 heatmap px) at (B, V, J, 2) ``peak_uv``."""
    B, V, J = peak_uv.shape[:3]
    peaks = MapPeaks(peak_uv[:, :, :, None, :], np.ones((B, V, J, 1)), np.full((B, V, J, 1), 2.0))
    return PeakUnary(peaks, np.ones((B, V, J)) if usable is None else usable, np.full((B, V), noise))


def _std(scene, peak_uv, usable=None, parts=PARTS, limb_std=None):
    rig, poses, affine, _ = scene
    frames = np.arange(len(poses))
    views = HeatmapViews.from_rig(rig, affine)
    uv = views.project(poses, frames)  # the estimate: the truth itself
    return joint_std(views, frames, poses, _unary(peak_uv, usable), uv, H36M17, limb_std, parts)


def test_view_residuals_score_as_the_unary_does(scene):
    truth = scene[3]
    rng = np.random.default_rng(0)
    unary = _unary(truth + rng.normal(scale=2.0, size=truth.shape))
    points = truth + rng.normal(scale=4.0, size=truth.shape)
    residual, var, ll = view_residuals(unary, points)
    expected_ll, expected_var = unary.view_log_likelihood(points[:, :, :, None, :])
    np.testing.assert_allclose(ll, expected_ll[..., 0], rtol=1e-12)
    np.testing.assert_allclose(var, expected_var[..., 0], rtol=1e-12)
    np.testing.assert_allclose(residual, points - unary.packed[..., 0, :2], rtol=1e-12)


def test_joints_whose_views_disagree_more_get_a_larger_std(scene):
    """Same frame noise for every joint, but the wrists' peaks scatter 5x more: only the a posteriori scale
    (each joint's own residuals) sees it; the curvature alone gives the wrists about the others' std.
    """
    truth = scene[3]
    rng = np.random.default_rng(1)
    scatter = np.full(truth.shape[2], 0.3)
    scatter[WRISTS] = 1.5  # heatmap px: below the robust floor, so every view stays in
    peaks = truth + rng.normal(size=truth.shape) * scatter[:, None]
    others = np.setdiff1d(np.arange(truth.shape[2]), WRISTS)

    def wrist_ratio(std):
        return np.median(std[:, WRISTS].mean(axis=1) / std[:, others].mean(axis=1))

    assert wrist_ratio(_std(scene, peaks)) > 2.0
    assert wrist_ratio(_std(scene, peaks, parts=())) < 1.5
    quiet = _std(scene, truth)  # exact peaks: chi^2 = 0, the view terms count (k + 5) / k times more
    np.testing.assert_array_less(quiet, _std(scene, truth, parts=()))


def test_a_rejected_view_that_could_be_right_widens_the_std(scene):
    truth = scene[3]
    peaks = truth.copy()
    peaks[:, 0, 5] += 3.4  # joint 5 (left knee), view 0: just beyond the floor (3 s, s^2 = 1 + 0.3^2 px^2)
    full = _std(scene, peaks)
    without = _std(scene, peaks, parts=("a_posteriori", "limb_ridge"))
    assert np.all(full[:, 5] > 1.15 * without[:, 5])  # 1.2-1.4 here
    np.testing.assert_allclose(np.delete(full, 5, axis=1), np.delete(without, 5, axis=1), rtol=1e-12)
    far = truth.copy()
    far[:, 0, 5] += 40.0  # an obvious outlier: the other three views rule it out, it adds next to nothing
    np.testing.assert_allclose(_std(scene, far), _std(scene, far, parts=("a_posteriori", "limb_ridge")), rtol=0.02)


def test_a_joint_seen_by_one_view_is_bounded_by_its_limbs(scene):
    poses, truth = scene[1], scene[3]
    usable = np.ones(truth.shape[:3])
    usable[:, 1:, 13] = 0.0  # the left wrist in view 0 only: its depth along the ray is free
    flat = _std(scene, truth, usable, parts=("a_posteriori", "rejected_views"))
    limbs = _std(scene, truth, usable)
    forearm = np.linalg.norm(poses[:, 13] - poses[:, 12], axis=-1)
    assert np.all(flat[:, 13] > 0.3)  # the flat 1 / m^2 ridge: about 1 m / sqrt(3)
    assert np.all(limbs[:, 13] <= forearm / np.sqrt(3) + 1e-9) and np.all(limbs[:, 13] > 0.05)
    np.testing.assert_allclose(np.delete(limbs, 13, axis=1), np.delete(flat, 13, axis=1), rtol=0.01)


def test_estimate_psm_std_ranks_joints_by_their_error():
    """End to end: 2D noise that differs per frame, view and joint (log-normal scale); the RPSM's std ranks
    its own errors (Spearman 0.44 here; the curvature alone, before issue 15's item 5, 0.27).
    """
    rig = load_shipped_rig("h36m_S9")
    poses = load_motion("builtin").joints[::13][:24]
    uv = np.moveaxis(rig.project(poses), 0, 1)
    lo, hi = uv.min(axis=2), uv.max(axis=2)
    affine = crop_affine((lo + hi) / 2, 1.25 * np.max(hi - lo, axis=-1), (64, 64))
    rng = np.random.default_rng(3)
    scatter = 0.25 * rng.lognormal(0.0, 0.7, (len(poses), 4, 17, 1))  # heatmap px
    maps = render_gaussians(apply_affine(affine, uv) + rng.normal(size=uv.shape) * scatter, 64, 64, sigma=2.0)
    priors = LimbPriors.from_poses(poses)
    result = estimate_psm(maps, HeatmapViews.from_rig(rig, affine), priors, tracker=LimbTracker(priors))
    error = np.linalg.norm(result.joints - poses, axis=-1).ravel()
    ranks = [np.argsort(np.argsort(x)) for x in (error, result.std.ravel())]
    assert np.corrcoef(*ranks)[0, 1] > 0.35
