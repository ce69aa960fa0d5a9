"""Label-free quality: reprojection, bone stability, leave-one-view-out, pose rate; the `mvpose quality` CLI."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mvpose_ros.cli import main
from mvpose_ros.core.evaluation.quality import (
    LIMB_JOINTS,
    assess,
    bone_length_std,
    leave_one_view_out_px,
    pose_rate,
    reprojection_px,
)
from mvpose_ros.core.geometry.triangulation import triangulate
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.pose_bag import write_pose_bag
from mvpose_ros.io.synthetic import SyntheticScene, load_motion, resolve_rig, write_synthetic_bag

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def rig():
    return resolve_rig("h36m:S9")


@pytest.fixture(scope="module")
def motion():
    return load_motion("builtin")


@pytest.fixture(scope="module")
def scene_2d(rig, motion):
    poses = motion.joints[:40:2]  # (F, J, 3) metres, real H36M motion
    points = np.moveaxis(rig.project(poses), 0, 1)  # (F, V, J, 2)
    return poses, points, np.ones(points.shape[:-1])


def test_exact_poses_score_zero(rig, scene_2d):
    poses, points, conf = scene_2d
    report = assess(poses, points, conf, rig)
    assert report["frames"] == len(poses) and report["views"] == 4
    assert report["reprojection_px_median"] < 1e-6
    assert report["loo_px_median"] < 1e-4
    assert report["bone_length_std_mm_median"] < 1e-3  # one subject's bone lengths in every frame
    assert report["pose_rate"] == 1.0 and report["detection_rate"] == 1.0


def test_shifted_view_shows_in_reprojection_and_loo(rig, scene_2d):
    poses, points, conf = scene_2d
    bad = points.copy()
    bad[:, 2] += (25.0, 0.0)  # camera 2's detections off by 25 px
    estimate = triangulate(bad, rig, conf)
    errors = reprojection_px(estimate, bad, conf, rig)
    assert np.nanmedian(errors[:, 2]) > np.nanmedian(errors[:, [0, 1, 3]])
    loo = leave_one_view_out_px(bad, conf, rig)
    per_view = np.nanmedian(loo[..., list(LIMB_JOINTS)], axis=(0, 2))
    assert per_view.argmax() == 2 and per_view[2] > 15.0


def test_low_confidence_and_missing_frames(rig, scene_2d):
    poses, points, conf = scene_2d
    conf = conf.copy()
    conf[:, 1] = 0.2  # below min_confidence: view 1 does not count
    errors = reprojection_px(poses + 0.05, points, conf, rig)
    assert np.isnan(errors[:, 1]).all() and np.isfinite(errors[:, 0]).all()
    gappy = poses.copy()
    gappy[:5] = np.nan
    assert pose_rate(gappy) == pytest.approx((len(poses) - 5) / len(poses))
    jitter = poses.copy()
    jitter[::2, 3] += (0.0, 0.0, 0.03)  # r_ankle moves 3 cm every other frame
    std = bone_length_std(jitter) * 1e3
    assert std[2] > 10.0 and std[0] < 1e-3  # r_knee-r_ankle varies, pelvis-r_hip does not


def test_bad_shapes_raise(rig, scene_2d):
    poses, points, conf = scene_2d
    with pytest.raises(MvposeError, match="detections must be"):
        assess(poses, points[:, :3], conf[:, :3], rig)
    with pytest.raises(MvposeError, match="poses must be"):
        assess(poses[:-1], points, conf, rig)
    with pytest.raises(MvposeError, match="at least 3 views"):
        leave_one_view_out_px(points[:, :2], conf[:, :2], rig.subset([0, 1]))


@pytest.fixture(scope="module")
def bags(tmp_path_factory, rig, motion):
    root = tmp_path_factory.mktemp("quality")
    scene = SyntheticScene(rig.scaled(0.25), motion)
    write_synthetic_bag(root / "dataset", scene, num_frames=6, stride=5)
    idx = scene.frame_indices(6, 5)
    stamps = [scene.stamp_ns(int(i)) for i in idx]
    poses = motion.joints[idx].copy()
    poses[:, :, 0] += 0.04  # the "estimate" is 4 cm off in x
    poses[-1] = np.nan  # and has no pose in the last frame
    write_pose_bag(root / "recorded", None, np.asarray(stamps), poses)  # like a graph recording: no rig
    return root


def test_cli_json_from_2d_topics(bags, capsys):
    assert main(["quality", str(bags / "recorded"), "--input", str(bags / "dataset"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["frames"] == 6 and report["detections"] == "bag"
    assert report["pose_rate"] == pytest.approx(5 / 6)
    assert 1.0 < report["reprojection_px_median"] < 40.0  # 4 cm at ~5 m on a 250 px wide grid: a few px
    assert report["loo_px_median"] < 0.5  # 2D ground truth agrees across views
    assert report["bone_length_std_mm_median"] < 1e-3


def test_cli_out_writes_overlays(bags, tmp_path, capsys):
    out = tmp_path / "figs"
    assert main(["quality", str(bags / "recorded"), "--input", str(bags / "dataset"), "--out", str(out)]) == 0
    assert "reprojection" in capsys.readouterr().out
    pngs = sorted(p.name for p in out.glob("overlay_*.png"))
    assert len(pngs) == 3 * 4 and (out / "poses_3d.png").stat().st_size > 1000
    assert json.loads((out / "quality.json").read_text())["figures"]


def test_cli_errors(bags, tmp_path):
    assert main(["quality", str(tmp_path / "none")]) == 2
    assert main(["quality", str(bags / "recorded")]) == 2  # no rig anywhere
    proc = subprocess.run([sys.executable, "-m", "mvpose_ros.cli", "quality", str(bags / "dataset"), "--json"],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2 and "/human_pose_3d" in proc.stderr
