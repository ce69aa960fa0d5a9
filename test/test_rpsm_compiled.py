"""The numba kernels of the RPSM against the numpy reference path, and the new unary's behaviour on real scenes.

Real shipped H36M S9 cameras (with their distortion) and real S11 walking motion; detector-like noise.
"""

import numpy as np
import pytest

from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.heatmaps.maps import apply_affine, crop_affine, render_gaussians
from mvpose_ros.core.heatmaps.peaks import find_peaks
from mvpose_ros.core.heatmaps.views import HeatmapViews
from mvpose_ros.core.pose3d import compiled
from mvpose_ros.core.pose3d.limb_online import LimbTracker, row_nanmedian
from mvpose_ros.core.pose3d.limb_priors import LimbPriors
from mvpose_ros.core.pose3d.max_product import refine_candidates, refine_pass
from mvpose_ros.core.pose3d.peak_unary import PeakUnary
from mvpose_ros.core.pose3d.pictorial import RpsmConfig, estimate_psm
from mvpose_ros.core.skeleton import H36M17
from mvpose_ros.io.synthetic import load_motion

needs_numba = pytest.mark.skipif(not compiled.wait(120), reason="numba is not importable")


@pytest.fixture(scope="module")
def scene():
    rig = load_shipped_rig("h36m_S9")
    poses = load_motion("builtin").joints[::23][:12]
    uv = np.moveaxis(rig.project(poses), 0, 1)  # (F, V, J, 2)
    lo, hi = uv.min(axis=2), uv.max(axis=2)
    affine = crop_affine((lo + hi) / 2, 1.25 * np.max(hi - lo, axis=-1), (64, 64))
    return rig, poses, uv, affine


def _noisy_maps(uv, affine, seed, size=64, sigma=2.0):
    rng = np.random.default_rng(seed)
    noisy = uv + rng.normal(scale=4.0, size=uv.shape)
    noisy[:, 1, 5] += 60.0  # an outlier in view 1 (left knee), every frame
    noisy[:, 2, [12, 13]] = noisy[:, 2, [15, 16]]  # a left/right confusion of the arm in view 2
    return render_gaussians(apply_affine(affine, noisy), size, size, sigma, rng.uniform(0.5, 1.0, uv.shape[:3]))


@needs_numba
def test_kernel_groups_compile_where_asked_for():
    assert set(compiled.PRODUCT) < set(compiled.GROUPS) and "refine_dp" not in compiled.PRODUCT
    assert compiled.ready() and set(compiled.PRODUCT) <= set(compiled.group_seconds)
    with pytest.raises(ValueError, match="unknown kernel groups"):
        compiled.ready("no_such_group")


@needs_numba
def test_compiled_projection_equals_numpy(scene):
    rig, poses, _, affine = scene
    points = poses[:3] + np.random.default_rng(0).normal(scale=0.3, size=poses[:3].shape)
    for a in (None, affine[:3]):
        fast = HeatmapViews.from_rig(rig, a)
        slow = HeatmapViews(fast.rig, fast.projections, fast.image_to_heatmap, compiled=False)
        x, y = fast.project(points, np.arange(3)), slow.project(points, np.arange(3))
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-9)


@needs_numba
@pytest.mark.parametrize("soft, grid", [(False, 3), (True, 3), (True, 2)])
def test_compiled_refine_pass_equals_numpy(soft, grid):
    rng = np.random.default_rng(4)
    joints = np.cumsum(rng.normal(scale=0.15, size=(5, 17, 3)), axis=1)
    cand = joints[:, :, None] + refine_candidates(grid, 0.1)
    unary = rng.normal(size=cand.shape[:3])
    lengths = np.linalg.norm(joints[:, [c for _, c in H36M17.edges]] - joints[:, [p for p, _ in H36M17.edges]],
                             axis=-1).mean(axis=0)
    std = np.full(16, 0.02) if soft else None
    assert compiled.wait(120, ("refine_dp",))  # compiled only where asked for: not one of compiled.PRODUCT
    fast = refine_pass(cand, unary, H36M17, lengths, 0.15, std, compiled=True)
    slow = refine_pass(cand, unary, H36M17, lengths, 0.15, std, compiled=False)
    np.testing.assert_array_equal(fast[0], slow[0])
    np.testing.assert_allclose(fast[1], slow[1], rtol=1e-12)


@needs_numba
def test_compiled_unary_equals_numpy(scene):
    rig, poses, uv, affine = scene
    maps = _noisy_maps(uv, affine, 1)[:3]
    peaks = find_peaks(maps, 2)
    usable = np.ones(maps.shape[:3], np.float32)
    noise = np.full((3, 4), 0.7)
    views = HeatmapViews.from_rig(rig, affine[:3])
    cand = (poses[:3, :, None] + refine_candidates(3, 0.05)).reshape(3, 17 * 27, 3)
    points = views.project(cand, np.arange(3))  # (3, 4, 17 * 27, 2): per joint, and as points shared by all
    per_joint = points.reshape(3, 4, 17, 27, 2)
    for pts in (per_joint, points.reshape(3, 4, 1, -1, 2)):
        fast = PeakUnary(peaks, usable, noise, compiled=True).log_score(pts, 1.5)
        slow = PeakUnary(peaks, usable, noise, compiled=False).log_score(pts, 1.5)
        np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=1e-12)


@needs_numba
@pytest.mark.parametrize("size, sigma", [(64, 2.0), (256, 1.0)])
def test_compiled_peaks_equal_numpy(scene, size, sigma):
    rig, poses, uv, _ = scene
    lo, hi = uv.min(axis=2), uv.max(axis=2)
    affine = crop_affine((lo + hi) / 2, 1.25 * np.max(hi - lo, axis=-1), (size, size))
    maps = _noisy_maps(uv, affine, 6, size, sigma)[:4]
    maps[:, 0, 3] = np.maximum(maps[:, 0, 3], 0.8 * maps[:, 0, 6])  # a second peak: the other ankle
    maps[1, 2] = 0.0  # empty maps
    fast, slow = find_peaks(maps, 2), find_peaks(maps, 2, compiled_ok=False)
    np.testing.assert_allclose(fast.uv, slow.uv, atol=1e-12)
    np.testing.assert_allclose(fast.height, slow.height, rtol=1e-12)
    np.testing.assert_allclose(fast.width, slow.width, rtol=1e-12)
    assert np.all(fast.height[:, 0, 3, 1] > 0) and np.all(fast.height[1, 2] == 0)


@needs_numba
def test_compiled_robust_start_equals_numpy(scene):
    from mvpose_ros.core.pose3d.robust_start import robust_peaks

    rig, poses, uv, affine = scene
    maps = _noisy_maps(uv, affine, 5)
    maps[2, 1] = 0.0  # a view without any detection in frame 2
    peaks = find_peaks(maps, 2)
    usable = (peaks.height[..., 0] > 0).astype(np.float32)
    fast_views = HeatmapViews.from_rig(rig, affine)
    slow_views = HeatmapViews(fast_views.rig, None, fast_views.image_to_heatmap, compiled=False)
    frames = np.arange(len(poses))
    fast = robust_peaks(fast_views, frames, peaks, usable, 64)
    slow = robust_peaks(slow_views, frames, peaks, usable, 64)
    np.testing.assert_array_equal(fast.inliers, slow.inliers)
    np.testing.assert_allclose(fast.points, slow.points, atol=1e-9)
    np.testing.assert_allclose(fast.noise, slow.noise, rtol=1e-9)


@needs_numba
def test_compiled_estimate_equals_the_numpy_reference(scene):
    rig, poses, uv, affine = scene
    maps = _noisy_maps(uv, affine, 2)
    views = HeatmapViews.from_rig(rig, affine)
    priors = LimbPriors.default()
    fast = estimate_psm(maps, views, priors, RpsmConfig())
    slow = estimate_psm(maps, views, priors, RpsmConfig(compiled=False))
    np.testing.assert_allclose(fast.joints, slow.joints, atol=1e-9)
    np.testing.assert_allclose(fast.std, slow.std, rtol=1e-9)
    np.testing.assert_allclose(fast.log_score, slow.log_score, rtol=1e-9)


@needs_numba
@pytest.mark.parametrize("groups", [("refine_passes",), ("refine_passes", "project_rig"),
                                    ("refine_passes", "project_rig", "find_peaks", "peak_log_score")])
def test_estimate_while_groups_still_compile_equals_the_numpy_reference(scene, groups):
    """A process uses each kernel group as soon as it is compiled: every mixed path gives the reference's estimate."""
    rig, poses, uv, affine = scene
    maps = _noisy_maps(uv, affine, 7)[:6]
    views = HeatmapViews.from_rig(rig, affine[:6])
    priors = LimbPriors.default()
    with compiled.only(*groups):
        assert compiled.ready(*groups) and not compiled.ready("robust_points")
        mixed = estimate_psm(maps, views, priors, RpsmConfig())
    assert compiled.ready()  # every group usable again after the block
    slow = estimate_psm(maps, views, priors, RpsmConfig(compiled=False))
    np.testing.assert_allclose(mixed.joints, slow.joints, atol=1e-9)
    np.testing.assert_allclose(mixed.std, slow.std, rtol=1e-9)
    np.testing.assert_allclose(mixed.log_score, slow.log_score, rtol=1e-9)


def test_peak_unary_outvotes_an_outlier_and_a_swap_and_beats_triangulation(scene):
    from mvpose_ros.core.geometry.triangulation import triangulate
    from mvpose_ros.core.heatmaps.maps import argmax_subpixel, invert_affine

    rig, poses, uv, affine = scene
    maps = _noisy_maps(uv, affine, 3)
    views = HeatmapViews.from_rig(rig, affine)
    result = estimate_psm(maps, views, LimbPriors.default(), RpsmConfig(), tracker=LimbTracker(LimbPriors.default()))
    peak_uv, peak = argmax_subpixel(maps)
    tri = triangulate(apply_affine(invert_affine(affine), peak_uv), rig, peak)
    bad = [5, 12, 13]  # each seen wrongly by one of the four views
    rpsm_err = np.linalg.norm(result.joints[:, bad] - poses[:, bad], axis=-1).mean()
    tri_err = np.linalg.norm(tri[:, bad] - poses[:, bad], axis=-1).mean()
    assert rpsm_err < 0.03 and rpsm_err < 0.2 * tri_err
    assert np.mean(result.support[:, bad] == 3) > 0.9  # the bad view is out of each joint's support (unless close)


def test_row_nanmedian_matches_numpy():
    values = np.random.default_rng(5).normal(size=(6, 9))
    values[1, 3:] = np.nan
    values[2] = np.nan
    expected = np.array([np.nan if np.all(np.isnan(r)) else np.nanmedian(r) for r in values])
    np.testing.assert_allclose(row_nanmedian(values), expected, equal_nan=True)


def test_limb_tracker_moves_from_the_priors_to_the_measured_lengths():
    priors = LimbPriors.default()
    tracker = LimbTracker(priors, window=50)
    np.testing.assert_allclose(tracker.estimate().lengths, priors.lengths)
    poses = load_motion("builtin").joints[:200]
    truth = np.linalg.norm(poses[:, [c for _, c in H36M17.edges]] - poses[:, [p for p, _ in H36M17.edges]],
                           axis=-1).mean(axis=0)
    rng = np.random.default_rng(6)
    support = np.full(poses.shape[:2], 4)
    support[:, 13] = 1  # the left wrist never confident: its limb keeps the prior
    tracker.update(poses + rng.normal(scale=0.01, size=poses.shape), support)
    estimate = tracker.estimate()
    wrist = H36M17.edges.index((12, 13))
    others = np.delete(np.arange(16), wrist)
    assert np.all(np.abs(estimate.lengths[others] - truth[others]) < 0.01)
    assert estimate.lengths[wrist] == pytest.approx(priors.lengths[wrist])
    assert np.all(estimate.std[others] < estimate.std[wrist]) and tracker.counts.max() == 50
