"""Synthetic scenes: real motion through a real rig, rendered bodies, occluder visibility, bags, the CLI."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mvpose_ros.cli import main
from mvpose_ros.core.calibration import save_rig
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.bag_reader import BagReader
from mvpose_ros.io.render import BodyStyle, Occluder, joint_visibility, render_view
from mvpose_ros.io.synthetic import (
    BUILTIN_MOTION,
    SyntheticScene,
    load_motion,
    place_occluders,
    resolve_rig,
    write_synthetic_bag,
)

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def rig_full():
    return resolve_rig("h36m:S9")


@pytest.fixture(scope="module")
def rig(rig_full):
    return rig_full.scaled(0.2)


@pytest.fixture(scope="module")
def motion():
    return load_motion("builtin")


def test_builtin_motion_is_metres_z_up(motion):
    assert BUILTIN_MOTION.stat().st_size < 300_000
    assert motion.joints.shape == (500, 17, 3) and motion.fps == 50
    pelvis_height = np.median(motion.joints[:, 0, 2])
    head_height = np.median(motion.joints[:, 10, 2])
    assert 0.8 < pelvis_height < 1.1 and 1.5 < head_height < 1.9
    assert "Human3.6M" in motion.source


def test_load_motion_errors(tmp_path):
    with pytest.raises(MvposeError, match="does not exist"):
        load_motion(tmp_path / "none.npz")
    np.savez(tmp_path / "nofield.npz", other=np.zeros(3))
    with pytest.raises(MvposeError, match="no field 'joints_3d_mm'"):
        load_motion(tmp_path / "nofield.npz")
    np.savez(tmp_path / "shape.npz", joints_3d_mm=np.zeros((4, 16, 3)))
    with pytest.raises(MvposeError, match=r"\(F, 17, 3\)"):
        load_motion(tmp_path / "shape.npz")
    (tmp_path / "text.npz").write_text("not a zip")
    with pytest.raises(MvposeError, match="not a readable .npz"):
        load_motion(tmp_path / "text.npz")


def test_ground_truth_is_the_rig_projection(rig, motion):
    scene = SyntheticScene(rig, motion)
    joints, uv, visible = scene.ground_truth(np.array([0, 100, 499]))
    np.testing.assert_allclose(joints, motion.joints[[0, 100, 499]])
    np.testing.assert_allclose(uv, np.moveaxis(rig.project(joints), 0, 1))
    # The H36M cameras frame the subject: every joint in every view, nothing hidden without occluders.
    assert visible.all()
    assert scene.stamp_ns(100) == 2_000_000_000


def test_occluder_hides_exactly_the_joints_behind_it(rig, motion):
    joints = motion.joints[0]
    camera = rig[0]
    pelvis = joints[0]
    towards = camera.center - pelvis
    box_centre = pelvis + 0.3 * towards  # on the segment camera -> pelvis
    box = Occluder(tuple(box_centre), (0.05, 0.05, 0.05))
    _, visible = joint_visibility(rig, joints, [box])
    assert not visible[0, 0]
    assert visible[1:, 0].all()
    assert visible[0, 10]  # the head is well above the 5 cm box
    # The rendered image shows the box, not the body, at the pelvis's pixel in view 0.
    style = BodyStyle()
    uv = np.round(camera.project(pelvis)).astype(int)
    without = render_view(camera, joints, style=style)
    with_box = render_view(camera, joints, occluders=[box], style=style)
    assert tuple(without[uv[1], uv[0]]) != tuple(with_box[uv[1], uv[0]])
    r, g, b = (int(c) for c in with_box[uv[1], uv[0]])
    assert max(r, g, b) - min(r, g, b) < 25  # grey occluder face, unlike the coloured body


def test_rendered_body_is_where_the_joints_project(rig, motion):
    joints = motion.joints[250]
    style = BodyStyle()
    for camera in rig:
        image = render_view(camera, joints, style=style)
        assert image.shape == (camera.height, camera.width, 3) and image.dtype == np.uint8
        uv = camera.project(joints)
        background = np.all(image == style.background, axis=-1)
        lo, hi = np.floor(uv.min(axis=0)).astype(int) - 6, np.ceil(uv.max(axis=0)).astype(int) + 6
        inside = np.zeros_like(background)
        inside[max(lo[1], 0):hi[1], max(lo[0], 0):hi[0]] = True
        coloured = np.ptp(image.astype(int), axis=-1) > 40  # body colours are saturated; floor and background grey
        assert coloured[inside].sum() > 50, camera.name
        assert coloured[~inside].sum() == 0, camera.name
        # Torso pixels (thorax) are drawn in body colours.
        u, v = np.round(uv[8]).astype(int)
        assert coloured[v, u], camera.name


def test_placed_occluders_hide_some_joints_in_some_views(rig, motion):
    occluders = place_occluders(4, motion, rig, seed=3)
    assert len(occluders) == 4
    scene = SyntheticScene(rig, motion, occluders)
    _, _, visible = scene.ground_truth(np.arange(0, 500, 10))
    hidden = ~visible
    assert 0.01 < hidden.mean() < 0.5
    assert hidden.any(axis=(0, 2)).sum() >= 2  # more than one view loses joints
    pelvis = motion.joints[:, 0, :2]
    for occluder in occluders:  # pillars stand outside the walking area
        assert np.linalg.norm(pelvis - np.asarray(occluder.center[:2]), axis=1).min() > 0.3


def test_synthetic_bag_holds_ground_truth(tmp_path, rig, motion):
    rig_small = rig.scaled(0.5)
    scene = SyntheticScene(rig_small, motion, place_occluders(2, motion, rig_small))
    count = write_synthetic_bag(tmp_path / "bag", scene, num_frames=3, stride=7, storage="mcap", image_format="raw")
    assert count == 3
    joints, uv, visible = scene.ground_truth(np.array([0, 7, 14]))
    with BagReader(tmp_path / "bag") as reader:
        frames = list(reader.frames())
    assert [f.stamp_ns for f in frames] == [scene.stamp_ns(i) for i in (0, 7, 14)]
    for k, frame in enumerate(frames):
        np.testing.assert_array_equal(frame.joints_3d, joints[k])
        np.testing.assert_array_equal(frame.keypoints_2d, uv[k])
        np.testing.assert_array_equal(frame.visibility, visible[k])
        np.testing.assert_array_equal(frame.images[2], scene.render(joints[k])[2])
        assert frame.metadata["fps"] == pytest.approx(50 / 7)


def test_cli_synthetic(tmp_path, rig_full, capsys):
    rig_file = tmp_path / "rig.yaml"
    save_rig(rig_full, rig_file)
    out = tmp_path / "bag"
    code = main(["convert", "synthetic", "--rig", str(rig_file), "--frames", "2", "--stride", "10",
                 "--scale", "0.1", "--occluders", "2", "--out", str(out), "--quiet"])
    assert code == 0
    with BagReader(out) as reader:
        assert reader.num_frames == 2
        assert [(c.width, c.height) for c in reader.rig] == [(c.width, c.height) for c in rig_full.scaled(0.1)]
    assert main(["convert", "synthetic", "--rig", str(rig_file), "--scale", "9", "--out", str(tmp_path / "x")]) == 2
    assert "--scale" in capsys.readouterr().err
    assert main(["convert", "synthetic", "--motion", str(tmp_path / "none.npz"), "--rig", str(rig_file),
                 "--out", str(tmp_path / "y")]) == 2


def test_cli_synthetic_subprocess(tmp_path, rig_full):
    rig_file = tmp_path / "rig.yaml"
    save_rig(rig_full, rig_file)
    out = tmp_path / "bag"
    result = subprocess.run([sys.executable, "-m", "mvpose_ros.cli", "convert", "synthetic", "--rig", str(rig_file),
                             "--frames", "2", "--scale", "0.05", "--storage", "sqlite3", "--out", str(out)],
                            capture_output=True, text=True, cwd=REPO)
    assert result.returncode == 0, result.stderr
    assert "wrote 2 frames x 4 cameras" in result.stderr
    assert "2/2 frames" in result.stderr  # the progress line
    assert (out / "metadata.yaml").is_file()
