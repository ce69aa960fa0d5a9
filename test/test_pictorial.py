import itertools

import numpy as np
import pytest

from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.geometry.triangulation import triangulate
from mvpose_ros.core.heatmaps.maps import apply_affine, crop_affine, render_gaussians, sample_bilinear
from mvpose_ros.core.heatmaps.views import HeatmapViews, mean_heatmap
from mvpose_ros.core.pose3d.dense_reference import max_product_dense, max_product_dense_grid
from mvpose_ros.core.pose3d.limb_priors import LimbPriors
from mvpose_ros.core.pose3d.max_product import (
    grid_offsets,
    limb_shell,
    max_product_grid,
    refine_candidates,
    refine_pass,
)
from mvpose_ros.core.pose3d.pictorial import RpsmConfig, estimate_psm
from mvpose_ros.core.skeleton import H36M17, Skeleton
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.synthetic import load_motion


def _random_tree(rng, joints):
    parents = [-1] + [int(rng.integers(0, j)) for j in range(1, joints)]
    return Skeleton(f"tree{joints}", tuple(f"j{j}" for j in range(joints)), tuple(parents))


def _config_score(bins, unary, points, skeleton, lengths, eps):
    """Total log score of one configuration, straight from the definition."""
    score = sum(unary[j, b] for j, b in enumerate(bins))
    for e, (p, c) in enumerate(skeleton.edges):
        if abs(np.linalg.norm(points[bins[p]] - points[bins[c]]) - lengths[e]) > eps:
            return -np.inf
    return score


def _brute_force(unary, points, skeleton, lengths, eps):
    """Best score over every configuration, vectorized over the M^J grid of assignments."""
    J, M = unary.shape
    total = np.zeros((M,) * J)
    for j in range(J):
        total = total + unary[j].reshape((1,) * j + (M,) + (1,) * (J - j - 1))
    dist = np.linalg.norm(points[:, None] - points[None], axis=-1)
    for e, (p, c) in enumerate(skeleton.edges):
        ok = np.abs(dist - lengths[e]) <= eps
        shape = [1] * J
        shape[p], shape[c] = M, M
        pw = np.where(ok, 0.0, -np.inf)
        total = total + (pw if p < c else pw.T).reshape(shape)
    return total.max()


@pytest.mark.parametrize("seed, joints, n", [(0, 3, 4), (1, 3, 4), (2, 4, 3), (3, 4, 3), (4, 3, 5)])
def test_fast_equals_dense_equals_brute_force_on_small_grids(seed, joints, n):
    rng = np.random.default_rng(seed)
    skeleton = _random_tree(rng, joints)
    bin_size = 0.1
    lengths = rng.uniform(0.6, 2.5, size=joints - 1) * bin_size
    eps = 0.45 * bin_size  # every length in range has some grid offset within eps
    # Integer log scores: every sum is exact, so the three maxima must be equal, not just close.
    unary = rng.integers(-20, 1, size=(2, joints, n, n, n)).astype(np.float64)
    points = grid_offsets(n, bin_size * (n - 1))
    bins, score = max_product_grid(unary, skeleton, lengths, eps, bin_size)
    dense_bins, dense_score = max_product_dense_grid(unary, skeleton, lengths, eps, bin_size)
    for b in range(2):
        flat = unary[b].reshape(joints, -1)
        best = _brute_force(flat, points, skeleton, lengths, eps)
        assert np.isfinite(best)
        assert score[b] == dense_score[b] == best
        # The argmax may differ on ties, but each must score the maximum.
        assert _config_score(bins[b], flat, points, skeleton, lengths, eps) == best
        assert _config_score(dense_bins[b], flat, points, skeleton, lengths, eps) == best


@pytest.mark.parametrize("seed, joints", [(5, 5), (6, 6)])
def test_fast_equals_dense_on_5_and_6_joint_trees(seed, joints):
    rng = np.random.default_rng(seed)
    skeleton = _random_tree(rng, joints)
    n, bin_size = 5, 0.1
    lengths = rng.uniform(0.5, 2.5, size=joints - 1) * bin_size
    unary = rng.normal(size=(3, joints, n, n, n)).astype(np.float32)
    bins, score = max_product_grid(unary, skeleton, lengths, 0.03, bin_size)
    dense_bins, dense_score = max_product_dense_grid(unary, skeleton, lengths, 0.03, bin_size)
    np.testing.assert_array_equal(score, dense_score)
    points = grid_offsets(n, bin_size * (n - 1))
    for b in range(3):
        got = _config_score(bins[b], unary[b].reshape(joints, -1).astype(np.float64), points, skeleton, lengths, 0.03)
        assert got == pytest.approx(float(score[b]), abs=1e-5)


def test_fast_equals_dense_for_the_h36m_skeleton_and_infeasible_limbs_fall_back_to_the_unary():
    rng = np.random.default_rng(7)
    priors = LimbPriors.default()
    n = 7
    bin_size = 2.0 / (n - 1)
    unary = rng.normal(size=(2, 17, n, n, n)).astype(np.float32)
    bins, score = max_product_grid(unary, H36M17, priors.lengths, 0.15, bin_size)
    dense_bins, dense_score = max_product_dense_grid(unary, H36M17, priors.lengths, 0.15, bin_size)
    np.testing.assert_array_equal(score, dense_score)
    # A limb no bin offset can realise: no configuration is valid.
    lengths = np.full(16, 0.5 * bin_size)
    bins, score = max_product_grid(unary, H36M17, lengths, 0.01, bin_size)
    assert np.all(score == -np.inf)
    np.testing.assert_array_equal(bins, np.argmax(unary.reshape(2, 17, -1), axis=-1))
    dense_bins, _ = max_product_dense(unary[0].reshape(17, -1), grid_offsets(n, 2.0), H36M17, lengths, 0.01)
    np.testing.assert_array_equal(dense_bins, bins[0])


def test_limb_shell_holds_exactly_the_offsets_within_epsilon():
    offsets = limb_shell(0.1, 0.25, 0.05)
    dist = 0.1 * np.linalg.norm(offsets, axis=-1)
    assert np.all(np.abs(dist - 0.25) <= 0.05)
    r = np.arange(-5, 6)
    every = np.stack(np.meshgrid(r, r, r, indexing="ij"), -1).reshape(-1, 3)
    inside = np.abs(0.1 * np.linalg.norm(every, axis=-1) - 0.25) <= 0.05
    assert len(offsets) == inside.sum()


@pytest.mark.parametrize("grid, joints, seed", [(2, 4, 8), (3, 3, 9), (2, 5, 10)])
def test_refine_pass_equals_brute_force(grid, joints, seed):
    rng = np.random.default_rng(seed)
    skeleton = _random_tree(rng, joints)
    centres = rng.normal(scale=0.05, size=(joints, 3))
    cand = centres[:, None] + refine_candidates(grid, 0.04)  # (J, C, 3)
    C = cand.shape[1]
    lengths = np.array([np.linalg.norm(centres[p] - centres[c]) for p, c in skeleton.edges])
    eps = 0.01
    unary = rng.integers(-9, 1, size=(joints, C)).astype(np.float64)
    choice, score = refine_pass(cand[None], unary[None], skeleton, lengths, eps)
    best = -np.inf
    for config in itertools.product(range(C), repeat=joints):
        pts = cand[np.arange(joints), config]
        if all(abs(np.linalg.norm(pts[p] - pts[c]) - lengths[e]) <= eps for e, (p, c) in enumerate(skeleton.edges)):
            best = max(best, unary[np.arange(joints), config].sum())
    assert np.isfinite(best) and score[0] == best
    pts = cand[np.arange(joints), choice[0]]
    assert unary[np.arange(joints), choice[0]].sum() == best
    assert all(abs(np.linalg.norm(pts[p] - pts[c]) - lengths[e]) <= eps for e, (p, c) in enumerate(skeleton.edges))


def test_refine_candidates_grids():
    two, three = refine_candidates(2, 0.2), refine_candidates(3, 0.2)
    assert two.shape == (8, 3) and three.shape == (27, 3)
    np.testing.assert_allclose(np.unique(two), [-0.05, 0.05])
    np.testing.assert_allclose(np.unique(three), [-0.1, 0.0, 0.1])
    with pytest.raises(MvposeError, match="refine_grid"):
        refine_candidates(4, 0.2)


def test_config_rejects_bad_parameters():
    for bad in ({"bins": 1}, {"refine_grid": 4}, {"epsilon": -1.0}, {"outside_policy": "ignore"}, {"passes": -1}):
        with pytest.raises(MvposeError, match=next(iter(bad))):
            RpsmConfig(**bad)
    assert RpsmConfig().bin_size == pytest.approx(2.0 / 15)


# ------------------------------------------------------------ real cameras and motion (shipped with the package)
@pytest.fixture(scope="module")
def scene():
    """The shipped real H36M S9 calibration and real S11 walking motion, as 64x64 crop heatmap geometry."""
    rig = load_shipped_rig("h36m_S9")
    poses = load_motion("builtin").joints[::61][:8]
    uv = np.moveaxis(rig.project(poses), 0, 1)  # (F, V, J, 2)
    lo, hi = uv.min(axis=2), uv.max(axis=2)
    affine = crop_affine((lo + hi) / 2, 1.25 * np.max(hi - lo, axis=-1), (64, 64))  # (F, V, 2, 3)
    heat_uv = apply_affine(affine, uv)
    return rig, poses, affine, heat_uv, LimbPriors.from_poses(poses)


def _mpjpe(a, b):
    return float(np.nanmean(np.linalg.norm(a - b, axis=-1)))


def test_noise_free_heatmaps_converge_to_millimetres(scene):
    """The coarse-to-fine passes of the sampled mean-heatmap unary (acb2ad8's; the peak unary's own test is
    below: it starts at the robust triangulation, so its first pass is already exact)."""
    rig, poses, affine, heat_uv, priors = scene
    maps = render_gaussians(heat_uv, 64, 64, sigma=2.0)
    views = HeatmapViews.from_rig(rig, affine)
    errors = {}
    for grid in (2, 3):
        result = estimate_psm(maps, views, priors, RpsmConfig(refine_grid=grid, unary="mean"))
        per_pass = [_mpjpe(h, poses) for h in result.history]
        errors[grid] = per_pass
        assert per_pass[0] < RpsmConfig().bin_size  # t = 0: within about a bin
        assert per_pass[-1] < 0.005  # a few millimetres after 10 passes
        assert per_pass[-1] < per_pass[3] < per_pass[1] < per_pass[0]
        assert result.joints.shape == (len(poses), 17, 3) and np.all(result.scores > 0.9)
        np.testing.assert_allclose(result.root, poses[:, 0], atol=0.01)
    assert errors[3][-1] <= errors[2][-1]  # the odd grid is the default for a reason


@pytest.mark.parametrize("size, sigma", [(64, 2.0), (64, 1.0), (256, 1.0)])
def test_peak_unary_is_exact_on_noise_free_maps_of_any_sharpness(scene, size, sigma):
    rig, poses, _, _, priors = scene
    uv = np.moveaxis(rig.project(poses), 0, 1)
    lo, hi = uv.min(axis=2), uv.max(axis=2)
    affine = crop_affine((lo + hi) / 2, 1.25 * np.max(hi - lo, axis=-1), (size, size))
    maps = render_gaussians(apply_affine(affine, uv), size, size, sigma=sigma)
    result = estimate_psm(maps, HeatmapViews.from_rig(rig, affine), priors, RpsmConfig())
    per_pass = [_mpjpe(h, poses) for h in result.history]
    assert per_pass[0] < RpsmConfig().bin_size  # t = 0 on the grid: within about a bin, however sharp the maps
    assert per_pass[-1] < 1e-4 and max(per_pass[1:]) < 1e-3  # the robust triangulation candidate, then kept
    assert np.all(result.scores > 0.9) and np.all(result.support == 4)
    assert np.all(result.std > 0) and np.all(result.std < 0.01)


def test_dense_solver_gives_the_same_estimate(scene):
    rig, poses, affine, heat_uv, priors = scene
    maps = render_gaussians(heat_uv[:2], 64, 64, sigma=2.0)
    views = HeatmapViews.from_rig(rig, affine[:2])
    config = RpsmConfig(bins=6, passes=2)
    fast = estimate_psm(maps, views, priors, config)
    dense = estimate_psm(maps, views, priors, config, solver=max_product_dense_grid)
    np.testing.assert_array_equal(fast.log_score, dense.log_score)
    np.testing.assert_allclose(fast.history[0], dense.history[0])


def test_rpsm_beats_triangulation_when_a_view_has_a_wrong_peak(scene):
    rig, poses, affine, heat_uv, priors = scene
    heat_uv = heat_uv.copy()
    sigma = 2.0
    maps = render_gaussians(heat_uv, 64, 64, sigma=sigma)
    # View 2 sees the left wrist on the right wrist (a left/right confusion), more strongly than the truth.
    wrong = render_gaussians(heat_uv[:, 2, 16:17], 64, 64, sigma=sigma)[:, 0]
    maps[:, 2, 13] = np.maximum(0.3 * maps[:, 2, 13], wrong)
    uv_img = np.moveaxis(rig.project(poses), 0, 1).copy()
    uv_img[:, 2, 13] = uv_img[:, 2, 16]
    tri = triangulate(uv_img, rig)
    result = estimate_psm(maps, HeatmapViews.from_rig(rig, affine), priors, RpsmConfig())
    tri_err = np.linalg.norm(tri[:, 13] - poses[:, 13], axis=-1).mean()
    rpsm_err = np.linalg.norm(result.joints[:, 13] - poses[:, 13], axis=-1).mean()
    assert rpsm_err < 0.5 * tri_err


def test_missing_views_policies_and_single_frames(scene):
    rig, poses, affine, heat_uv, priors = scene
    maps = render_gaussians(heat_uv[:3], 64, 64, sigma=2.0)
    maps[0, 1] = np.nan  # frame 0: view 1 missing
    maps[1, 1:] = np.nan  # frame 1: one view left -> no root -> NaN
    maps[2, :, 5] = np.nan  # frame 2: joint 5 seen by no view -> NaN joint
    views = HeatmapViews.from_rig(rig, affine[:3])
    for policy in ("zero", "visible"):
        result = estimate_psm(maps, views, priors, RpsmConfig(outside_policy=policy, passes=4))
        assert _mpjpe(result.joints[0], poses[0]) < 0.03
        assert np.all(np.isnan(result.joints[1])) and result.log_score[1] == -np.inf
        assert np.all(np.isnan(result.joints[2, 5])) and np.all(np.isfinite(np.delete(result.joints[2], 5, 0)))
    single = estimate_psm(maps[0], HeatmapViews.from_rig(rig, affine[0]), priors, RpsmConfig(passes=4))
    assert single.joints.shape == (17, 3) and single.history.shape == (5, 17, 3)
    np.testing.assert_allclose(single.joints, result.joints[0])
    with pytest.raises(MvposeError, match="heatmaps"):
        estimate_psm(maps[:, :3], views, priors)
    with pytest.raises(MvposeError, match="frames"):
        estimate_psm(maps[:2], views, priors)


def test_outside_policies_differ_only_where_a_view_misses_the_point(scene):
    rig, poses, affine, heat_uv, priors = scene
    maps = render_gaussians(heat_uv[:1], 64, 64, sigma=2.0)
    views = HeatmapViews.from_rig(rig, affine[:1])
    points = np.stack([poses[0, 0], poses[0, 0] + [0.0, 0.0, 5.0]])[None]  # the pelvis, and 5 m above it
    uv = views.project(points, np.array([0]))[:, :, None]
    usable = np.ones((1, 4, 17), np.float32)
    zero = mean_heatmap(maps, usable, uv, "zero")
    visible = mean_heatmap(maps, usable, uv, "visible")
    assert zero[0, 0, 0] == pytest.approx(visible[0, 0, 0]) and zero[0, 0, 0] > 0.9
    assert zero[0, 0, 1] == visible[0, 0, 1] == 0.0  # off every crop
    usable[0, 0] = 0.0  # view 0 unusable: left out of both means
    without = mean_heatmap(maps, usable, uv, "zero")[0, :, 0]
    assert without[0] == pytest.approx(np.mean(sample_bilinear(maps[0, 1:, 0], uv[0, 1:, 0])[:, 0]))
