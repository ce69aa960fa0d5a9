"""Epipolar geometry and geometric fusion on real Human3.6M cameras (shipped rig; mocap from ../shared)."""

import numpy as np
import pytest
import torch

from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.fusion.epipolar import (
    epipolar_band,
    epipolar_band_mask,
    epipolar_lines,
    epipolar_matrix,
    epipolar_samples,
    fundamental_matrix,
    pixel_grid,
)
from mvpose_ros.core.fusion.fusion_layer import CrossViewFusion, SparseCrossViewFusion, module_bytes
from mvpose_ros.core.fusion.geometric import EpipolarBandFusion, EpipolarFusion
from mvpose_ros.core.heatmaps.maps import crop_affine, render_gaussians, sample_bilinear
from mvpose_ros.errors import MvposeError

SIZE = 32


def _grid_cameras(rig_name="h36m_S11", size=SIZE):
    rig = load_shipped_rig(rig_name)
    return [c.scaled(size / c.width, size / c.height) for c in rig]


def _points(n, seed=0):
    """3D points (metres) where H36M subjects stand: |x|, |y| < 1.5, height 0.1 to 1.8."""
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-1.5, 1.5, n), rng.uniform(-1.5, 1.5, n), rng.uniform(0.1, 1.8, n)])


def test_fundamental_matrix_satisfies_the_epipolar_constraint():
    cams = _grid_cameras()
    X = _points(50)
    F = fundamental_matrix(cams[0].projection_matrix, cams[2].projection_matrix)
    x_u = cams[0].undistort_points(cams[0].project(X))
    x_v = cams[2].undistort_points(cams[2].project(X))
    lines, valid = epipolar_lines(cams[0], cams[2])
    assert valid.all()
    h = lambda p: np.column_stack([p, np.ones(len(p))])  # noqa: E731
    assert np.abs(np.sum(h(x_v) * (h(x_u) @ F.T), axis=1)).max() < 1e-9 * np.abs(F).sum() * 1e4
    # normalized lines give distances in pixels: the true match lies on the line
    line_of = lambda p: np.column_stack([p, np.ones(len(p))]) @ F.T  # noqa: E731
    lin = line_of(x_u)
    dist = np.abs(np.sum(lin * h(x_v), axis=1)) / np.hypot(lin[:, 0], lin[:, 1])
    assert dist.max() < 1e-6


def test_samples_follow_the_distorted_curve_through_the_match():
    cams = _grid_cameras(size=64)
    X = _points(20, seed=1)
    u_px, v_px = cams[1].project(X), cams[3].project(X)
    samples = epipolar_samples(cams[1], cams[3])
    # nearest grid pixel of each projection in u, and the closest sample on its curve to the match in v
    idx = np.round(u_px[:, 1]).astype(int) * 64 + np.round(u_px[:, 0]).astype(int)
    uv, valid = samples.uv[idx].numpy(), samples.valid[idx].numpy()
    gap = np.where(valid, np.linalg.norm(uv - v_px[:, None], axis=-1), np.inf).min(1)
    assert np.all(gap < 1.5)  # rounding u to its pixel moves the line by < ~1 px, samples ~0.7 px apart
    assert samples.spacing[idx].max() < 1.0


def _max_fusion_ridge(cams, X, u, v, reduce="max"):
    sigma = 1.5
    fusion = EpipolarFusion.for_cameras([cams[u], cams[v]], reduce=reduce)
    heat = np.zeros((2, 1, SIZE, SIZE), np.float32)
    heat[1, 0] = render_gaussians(cams[v].project(X)[None], SIZE, SIZE, sigma)[0]
    warped = fusion.warp(torch.from_numpy(heat)[None])[0, 0, 0, 0].numpy()  # u <- v
    return warped, cams[u].project(X)


def test_max_fusion_draws_a_ridge_through_the_true_point():
    # Neighbouring H36M cameras see each other (epipole inside the image: every line passes it, so a
    # blob near it is hit by many lines); diagonal ones do not.
    cams = _grid_cameras()
    for u, v in [(0, 1), (2, 3), (3, 0), (0, 2), (1, 3)]:
        for X in _points(3, seed=u + 10 * v):
            warped, target = _max_fusion_ridge(cams, X, u, v)
            col, row = np.round(target).astype(int)
            assert warped[row, col] > 0.6  # peak 1; pixel rounding loses a little
            assert warped[row, col] > 5 * np.median(warped)
            assert (warped > 0.5).mean() < 0.3  # a ridge, not a flood


def test_ridge_with_real_mocap_joints(shared_dir):
    data = np.load(shared_dir / "data" / "mocap" / "h36m_S11_walking_1.npz")
    joints = data["joints_3d_mm"][::100].reshape(-1, 3) / 1000.0
    cams = _grid_cameras()
    warped, target = _max_fusion_ridge(cams, joints[5], 1, 2)
    col, row = np.round(target).astype(int)
    assert warped[row, col] > 0.6 and np.median(warped) < 0.05


def test_sum_is_the_line_integral_and_mean_divides_by_samples():
    cams = _grid_cameras()
    X = _points(1, seed=3)[0]
    warped_sum, target = _max_fusion_ridge(cams, X, 0, 2, reduce="sum")
    col, row = np.round(target).astype(int)
    # across-line integral of a unit Gaussian of sigma 1.5 px: sqrt(2 pi) * 1.5
    assert warped_sum[row, col] == pytest.approx(np.sqrt(2 * np.pi) * 1.5, rel=0.3)
    warped_mean, _ = _max_fusion_ridge(cams, X, 0, 2, reduce="mean")
    assert 0 < warped_mean[row, col] < warped_sum[row, col] / 5


def test_sum_and_max_equal_a_hand_reduction_of_bilinear_samples():
    cams = _grid_cameras(size=16)[:3]
    rng = np.random.default_rng(8)
    x = rng.random((1, 3, 2, 16, 16)).astype(np.float32)
    warped = {r: EpipolarFusion.for_cameras(cams, reduce=r).warp(torch.from_numpy(x))[0].numpy()
              for r in ("sum", "max", "mean")}
    for u in range(3):
        for slot, v in enumerate([w for w in range(3) if w != u]):
            s = epipolar_samples(cams[u], cams[v])
            uv, valid, step = s.uv.numpy(), s.valid.numpy(), s.spacing.numpy()
            values = sample_bilinear(x[0, v][:, None], uv.reshape(1, -1, 2)).reshape(2, 256, -1)  # (J, HW, K)
            total = np.where(valid, values, 0).sum(-1)
            peak = np.where(valid.any(-1), np.where(valid, values, -np.inf).max(-1), 0)
            count = np.maximum(valid.sum(-1), 1)
            assert np.allclose(warped["sum"][u, slot].reshape(2, 256), total * step, atol=1e-4)
            assert np.allclose(warped["max"][u, slot].reshape(2, 256), peak, atol=1e-5)
            assert np.allclose(warped["mean"][u, slot].reshape(2, 256), total / count, atol=1e-5)


def test_crop_cameras_work_like_scaled_ones():
    rig = load_shipped_rig("h36m_S11")
    X = _points(1, seed=4)[0]
    cams = []
    for cam in rig:  # a 400 px crop around the point's projection, to a 32 px heatmap
        A = crop_affine(cam.project(X) + 30.0, 400.0, (SIZE, SIZE))
        cams.append(cam.with_affine(A, SIZE, SIZE))
    warped, target = _max_fusion_ridge(cams, X, 0, 1)
    col, row = np.round(target).astype(int)
    assert warped[row, col] > 0.6 and np.median(warped) < 0.05


def test_band_mask_holds_the_match_and_is_sparse():
    cams = _grid_cameras()
    X = _points(30, seed=5)
    mask = epipolar_band_mask(cams[0], cams[1], 1.5)  # (source in v=1, target in u=0)
    pu, pv = np.round(cams[0].project(X)).astype(int), np.round(cams[1].project(X)).astype(int)
    inside = (pu >= 0).all(1) & (pu < SIZE).all(1) & (pv >= 0).all(1) & (pv < SIZE).all(1)
    src, tgt = pv[inside, 1] * SIZE + pv[inside, 0], pu[inside, 1] * SIZE + pu[inside, 0]
    assert mask[src, tgt].float().mean() > 0.9
    assert mask.float().mean() < 0.15
    source, target, distance = epipolar_band(cams[0], cams[1], 1.5)
    assert len(source) == int(mask.sum()) and float(distance.max()) <= 1.5


def test_geometric_init_reproduces_epipolar_sum_for_dense_and_sparse():
    cams = _grid_cameras(size=16)
    x = torch.from_numpy(render_gaussians(
        np.stack([c.project(_points(2, seed=6)) for c in cams])[None], 16, 16, 1.0))  # (1, V, 2, 16, 16)
    reference = EpipolarFusion.for_cameras(cams, reduce="sum")(x)
    dense = CrossViewFusion.from_geometry(cams, reduce="sum")
    sparse = SparseCrossViewFusion.from_geometry(cams, band_px=1.5)
    assert torch.allclose(dense(x), reference, atol=1e-4)
    assert torch.allclose(sparse(x), reference, atol=1e-4)
    assert torch.equal(dense.weight[4], epipolar_matrix(cams[1], cams[2]))  # pair 4 = (1, 2)
    assert module_bytes(sparse) < 0.4 * module_bytes(dense)


def test_band_fusion_transfers_to_another_rig_and_learns_its_width():
    cams = _grid_cameras(size=16)
    X = _points(2, seed=7)
    x = torch.from_numpy(render_gaussians(np.stack([c.project(X) for c in cams])[None], 16, 16, 1.0))
    band = EpipolarBandFusion.for_cameras(cams, sigma=0.5, max_sigma=1.0, profile_bins=4)
    out = band(x)
    reference = EpipolarFusion.for_cameras(cams, reduce="sum")(x)
    assert torch.corrcoef(torch.stack([out.flatten(), reference.flatten()]))[0, 1] > 0.95
    out.square().sum().backward()
    assert band.raw_sigma.grad.abs() > 0 and band.log_scale.grad.abs() > 0 and band.profile.grad.abs().sum() > 0
    other = [c.scaled(16 / c.width, 16 / c.height) for c in load_shipped_rig("h36m_S1")]
    band.set_cameras(other)
    x_other = torch.from_numpy(render_gaussians(np.stack([c.project(X) for c in other])[None], 16, 16, 1.0))
    assert torch.isfinite(band(x_other)).all()


def test_geometric_fusion_needs_matching_cameras():
    cams = _grid_cameras()
    fusion = EpipolarFusion(4, (SIZE, SIZE))
    with pytest.raises(MvposeError, match="set_cameras"):
        fusion(torch.zeros(1, 4, 1, SIZE, SIZE))
    with pytest.raises(MvposeError, match="heatmap-grid cameras"):
        fusion.set_cameras(load_shipped_rig("h36m_S11").cameras)
    with pytest.raises(MvposeError, match="3 cameras"):
        fusion.set_cameras(cams[:3])
    with pytest.raises(MvposeError, match="share a centre"):
        epipolar_lines(cams[0], cams[0])
    assert pixel_grid(3, 2).tolist()[4] == [1.0, 1.0]
