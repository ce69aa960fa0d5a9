from pathlib import Path

import numpy as np
import pytest

from mvpose_ros.core.evaluation.metrics import (
    head_size_from_crop,
    head_size_from_joints,
    jdr,
    jdr_report,
    joint_errors,
    missing_joints,
    mpjpe,
    mpjpe_per_action,
    mpjpe_per_joint,
    pa_mpjpe,
    per_frame_errors,
    procrustes_align,
)
from mvpose_ros.core.geometry.camera import quaternion_to_rotation
from mvpose_ros.core.pose3d.limb_priors import LimbPriors
from mvpose_ros.core.skeleton import H36M17, H36M_MPII_UNION20, MPII16, TOTALCAPTURE21
from mvpose_ros.errors import MvposeError

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


def _kinematic_poses(frames: int, seed: int = 0) -> np.ndarray:
    """(F, 17, 3) metres: random limb directions on the shipped prior bone lengths (no ../shared needed)."""
    rng = np.random.default_rng(seed)
    lengths = LimbPriors.default().lengths
    poses = np.zeros((frames, H36M17.num_joints, 3))
    poses[:, 0] = rng.normal(scale=2.0, size=(frames, 3)) + [0.0, 0.0, 1.0]
    edge_of = {c: e for e, (_, c) in enumerate(H36M17.edges)}
    for j in H36M17.topological_order[1:]:
        direction = rng.normal(size=(frames, 3))
        direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
        poses[:, j] = poses[:, H36M17.parents[j]] + lengths[edge_of[j]] * direction
    return poses


@pytest.fixture(scope="module")
def poses() -> np.ndarray:
    """(F, 17, 3) metres of real H36M motion (every 5th frame); random poses on real bone lengths without it."""
    clip = SHARED / "data" / "mocap" / "h36m_S11_walking_1.npz"
    if not clip.exists():
        return _kinematic_poses(300)
    return np.load(clip)["joints_3d_mm"][::5].astype(np.float64) / 1000.0


def _random_similarity(rng, frames):
    q = rng.normal(size=(frames, 4))
    rotations = np.stack([quaternion_to_rotation(v / np.linalg.norm(v)) for v in q])
    scales = rng.uniform(0.5, 2.0, size=frames)
    shifts = rng.normal(scale=3.0, size=(frames, 3))
    return rotations, scales, shifts


def _apply(poses, rotations, scales, shifts):
    return scales[:, None, None] * np.einsum("fij,fkj->fki", rotations, poses) + shifts[:, None, :]


def test_mpjpe_of_a_pose_and_a_known_offset(poses):
    assert mpjpe(poses, poses) == 0.0
    offset = np.array([0.03, -0.04, 0.0])  # 5 cm
    shifted = poses + offset
    assert mpjpe(shifted, poses) == pytest.approx(0.05, abs=1e-12)
    np.testing.assert_allclose(mpjpe_per_joint(shifted, poses), 0.05, atol=1e-12)
    np.testing.assert_allclose(per_frame_errors(shifted, poses), 0.05, atol=1e-12)
    # protocol 1 does not align: a shift is an error, but PA removes it
    assert pa_mpjpe(shifted, poses) < 1e-9


def test_nan_joints_are_ignored_and_counted(poses):
    rng = np.random.default_rng(0)
    pred = poses + rng.normal(scale=0.02, size=poses.shape)
    errors = np.linalg.norm(pred - poses, axis=-1)
    pred[::4, H36M17.index("r_wrist")] = np.nan
    gt = poses.copy()
    gt[1::4, H36M17.index("head")] = np.nan
    gone = np.zeros(errors.shape, bool)
    gone[::4, H36M17.index("r_wrist")] = True
    gone[1::4, H36M17.index("head")] = True
    assert missing_joints(pred, gt) == gone.sum()
    assert mpjpe(pred, gt) == pytest.approx(errors[~gone].mean(), rel=1e-12)
    assert np.isnan(joint_errors(pred, gt)[gone]).all()
    per_joint = mpjpe_per_joint(pred, gt)
    wrist = H36M17.index("r_wrist")
    assert per_joint[wrist] == pytest.approx(errors[~gone[:, wrist], wrist].mean(), rel=1e-12)
    pred[0] = np.nan
    assert np.isnan(per_frame_errors(pred, gt)[0]) and np.isfinite(per_frame_errors(pred, gt)[1:]).all()
    assert np.isnan(mpjpe(np.full_like(gt, np.nan), gt))
    assert np.isnan(mpjpe_per_joint(np.where(np.arange(17)[:, None] == 3, np.nan, pred), gt)[3])


def test_pa_mpjpe_is_invariant_to_similarity_transforms(poses):
    rng = np.random.default_rng(1)
    rotations, scales, shifts = _random_similarity(rng, poses.shape[0])
    moved = _apply(poses, rotations, scales, shifts)
    assert mpjpe(moved, poses) > 0.5
    assert pa_mpjpe(moved, poses) < 1e-9
    noisy = poses + rng.normal(scale=0.02, size=poses.shape)
    noisy_moved = _apply(noisy, rotations, scales, shifts)
    assert pa_mpjpe(noisy_moved, poses) == pytest.approx(pa_mpjpe(noisy, poses), rel=1e-9)
    assert pa_mpjpe(noisy, poses) < mpjpe(noisy, poses)
    # a mirror image is not a similarity transform: no reflection is allowed
    mirrored = poses * np.array([-1.0, 1.0, 1.0])
    assert pa_mpjpe(mirrored, poses) > 0.02


def _small_rotation(rng):
    q = np.r_[0.01 * rng.normal(size=3), 1.0]
    return quaternion_to_rotation(q / np.linalg.norm(q))


def test_procrustes_is_optimal_and_rigid_mode_keeps_scale(poses):
    rng = np.random.default_rng(2)
    gt = poses[:20]
    pred = 1.2 * gt + rng.normal(scale=0.03, size=gt.shape)
    aligned = procrustes_align(pred, gt)
    best = ((aligned - gt) ** 2).sum(axis=(-1, -2))
    centre = aligned.mean(axis=-2, keepdims=True)
    for _ in range(20):  # any nearby similarity of the aligned pose fits worse (least squares optimum)
        rotations = np.stack([_small_rotation(rng) for _ in range(20)])
        scales = 1 + 0.01 * rng.normal(size=20)
        shifts = 0.002 * rng.normal(size=(20, 3))
        other = _apply(aligned - centre, rotations, scales, shifts) + centre
        assert (((other - gt) ** 2).sum(axis=(-1, -2)) >= best - 1e-12).all()
    rigid = procrustes_align(1.5 * gt, gt, scale=False)
    assert mpjpe(rigid, gt) > 0.01 and pa_mpjpe(1.5 * gt, gt) < 1e-9


def test_procrustes_nan_handling_and_batch_shape(poses):
    pred = np.stack([poses[:6], poses[6:12]], axis=1)  # (6, 2, 17, 3): any leading shape
    assert procrustes_align(pred, pred).shape == (6, 2, 17, 3)
    holed = poses[:4].copy()
    holed[0, 3:] = np.nan  # only 3 joints left: still fitted
    holed[1, 2:] = np.nan  # only 2: cannot fit, NaN pose
    holed[2, 5] = np.nan
    aligned = procrustes_align(holed, poses[:4])
    assert np.isfinite(aligned[0, :3]).all() and np.isnan(aligned[0, 3:]).all()
    assert np.isnan(aligned[1]).all()
    assert np.isnan(aligned[2, 5]).all() and np.isfinite(np.delete(aligned[2], 5, axis=0)).all()
    np.testing.assert_allclose(aligned[3], poses[3], atol=1e-12)


def test_mpjpe_per_action_averages(poses):
    gt = poses[:40]
    pred = gt.copy()
    pred[:10] += [0.01, 0.0, 0.0]
    pred[10:] += [0.0, 0.03, 0.0]
    actions = ["Walk"] * 10 + ["Sitting"] * 30
    result = mpjpe_per_action(pred, gt, actions)
    assert list(result) == ["Walk", "Sitting", "Average", "AllFrames"]
    assert result["Walk"] == pytest.approx(0.01) and result["Sitting"] == pytest.approx(0.03)
    assert result["Average"] == pytest.approx(0.02)  # mean over actions
    assert result["AllFrames"] == pytest.approx((10 * 0.01 + 30 * 0.03) / 40)  # mean over frames
    assert mpjpe_per_action(pred, gt, actions, aligned=True)["Average"] < 1e-9
    pred[10:] = np.nan
    result = mpjpe_per_action(pred, gt, actions)
    assert np.isnan(result["Sitting"]) and result["Average"] == pytest.approx(0.01)
    with pytest.raises(MvposeError, match="39 action labels for 40 frames"):
        mpjpe_per_action(pred, gt, actions[:-1])
    with pytest.raises(MvposeError, match="reserved"):
        mpjpe_per_action(pred, gt, ["Average"] * 40)
    with pytest.raises(MvposeError, match="must both be"):
        mpjpe(pred[:, :16], gt)


def test_head_size_definitions(poses):
    # 3D in, 3D distance out: twice H36M's 115 mm neck_nose -> head segment
    np.testing.assert_allclose(head_size_from_joints(poses), 0.230, atol=1e-3)
    pixels = poses[..., [0, 2]] * 400.0  # a side view, 400 px per metre
    expected = 2 * np.linalg.norm(pixels[:, H36M17.index("head")] - pixels[:, H36M17.index("neck_nose")], axis=-1)
    np.testing.assert_allclose(head_size_from_joints(pixels), expected)
    np.testing.assert_allclose(head_size_from_joints(pixels, factor=1.0), expected / 2)
    mpii = np.zeros((2, 16, 2))
    mpii[:, MPII16.index("head_top")] = [[0, -30], [40, 0]]
    np.testing.assert_allclose(head_size_from_joints(mpii, MPII16), [30, 40])
    union = np.full((1, 20, 2), np.nan)
    union[0, H36M_MPII_UNION20.index("mpii_upper_neck")] = [0, 0]
    union[0, H36M_MPII_UNION20.index("mpii_head_top")] = [0, 25]
    np.testing.assert_allclose(head_size_from_joints(union, H36M_MPII_UNION20), [25])  # MPII fallback
    assert head_size_from_crop(256) == pytest.approx(25.6)
    np.testing.assert_allclose(head_size_from_crop(np.array([256, 320])), [25.6, 32.0])
    with pytest.raises(MvposeError, match="totalcapture21"):
        head_size_from_joints(np.zeros((1, 21, 2)), TOTALCAPTURE21)


def test_jdr_counts_hits_misses_and_leaves_out_invisible(poses):
    rng = np.random.default_rng(3)
    gt = poses[:50, :, [0, 2]] * 400.0 + 500.0  # (50, 17, 2) pixels
    head = head_size_from_joints(gt)
    angle = rng.uniform(0, 2 * np.pi, size=gt.shape[:-1])
    direction = np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    near = rng.random(gt.shape[:-1]) < 0.7  # 70 % within 0.4 head sizes, the rest at 0.6
    radius = np.where(near, 0.4, 0.6) * head[:, None]
    pred = gt + radius[..., None] * direction
    np.testing.assert_allclose(jdr(pred, gt, head), near.mean(axis=0))
    visible = rng.random(gt.shape[:-1]) < 0.8
    pred_missing = pred.copy()
    pred_missing[:5, 0] = np.nan  # no detection: a miss
    rates = jdr(pred_missing, gt, head, visible)
    hit = near.copy()
    hit[:5, 0] = False
    np.testing.assert_allclose(rates, (hit & visible).sum(axis=0) / visible.sum(axis=0))
    gt_holed = gt.copy()
    gt_holed[:, 3] = np.nan  # no ground truth for a joint: NaN rate
    assert np.isnan(jdr(pred, gt_holed, head)[3])
    assert jdr(pred, gt, 25.6).shape == (17,)  # one scalar head size for all images
    assert (jdr(gt, gt, head) == 1).all()
    with pytest.raises(MvposeError, match="head_size"):
        jdr(pred, gt, head[:10])


def test_jdr_report_groups_like_table_3():
    rates = np.linspace(0.5, 1.0, 17)
    report = jdr_report(rates)
    assert list(report) == [
        "Shoulder", "Elbow", "Wrist", "Hip", "Knee", "Ankle", "Root", "Belly", "Neck", "Nose", "Head", "Average",
    ]
    idx = H36M17.index
    assert report["Shoulder"] == pytest.approx((rates[idx("l_shoulder")] + rates[idx("r_shoulder")]) / 2)
    assert report["Ankle"] == pytest.approx((rates[idx("l_ankle")] + rates[idx("r_ankle")]) / 2)
    assert report["Nose"] == rates[idx("neck_nose")] and report["Root"] == rates[idx("pelvis")]
    assert report["Average"] == pytest.approx(rates.mean())
    tc_head = rates.copy()
    tc_head[idx("head")] = np.nan
    assert jdr_report(tc_head)["Average"] == pytest.approx(np.delete(rates, idx("head")).mean())
    assert "upper_neck" in jdr_report(np.ones(16), MPII16)
    with pytest.raises(MvposeError, match=r"\(17,\)"):
        jdr_report(np.ones(16))
