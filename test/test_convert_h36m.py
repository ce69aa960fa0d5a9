"""`mvpose convert h36m`: the official code's layout (annotation pickle + image folders), written by the test.

The fixture renders real H36M S11 walking motion through the real S9 cameras (shrunk), saves the images as
the official code names them and pickles records in its format, then converts and compares with the truth.
"""

import pickle

import cv2
import numpy as np
import pytest

from mvpose_ros.cli import main
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.bag_reader import BagReader
from mvpose_ros.io.h36m import convert_h36m, load_annotations
from mvpose_ros.io.synthetic import SyntheticScene, load_motion, resolve_rig

FRAMES = (1, 6, 11)  # image ids (every 5th frame, as the official data is subsampled)


@pytest.fixture(scope="module")
def rig():
    """The real H36M S9 rig shipped with the package, shrunk to small images."""
    return resolve_rig("h36m:S9").scaled(0.08)


def _camera_record(camera) -> dict:
    k1, k2, k3, p1, p2 = camera.dist
    return {"R": camera.R.copy(), "T": (camera.center * 1000.0).reshape(3, 1), "fx": camera.K[0, 0],
            "fy": camera.K[1, 1], "cx": camera.K[0, 2], "cy": camera.K[1, 2],
            "k": np.array([[k1], [k2], [k3]]), "p": np.array([[p1], [p2]]), "name": camera.name}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, rig):
    root = tmp_path_factory.mktemp("h36m")
    motion = load_motion("builtin")
    scene = SyntheticScene(rig, motion)
    records, truth = [], {}
    for action, subaction in ((2, 1), (15, 2)):
        for image_id in FRAMES:
            joints = motion.joints[image_id + 20 * action]
            truth[(action, subaction, image_id)] = joints
            images = scene.render(joints)
            for camera_id, (camera, image) in enumerate(zip(rig, images)):
                folder = f"s_09_act_{action:02d}_subact_{subaction:02d}_ca_{camera_id + 1:02d}"
                name = f"{folder}/{folder}_{image_id:06d}.jpg"
                (root / "images" / folder).mkdir(parents=True, exist_ok=True)
                cv2.imwrite(str(root / "images" / name), cv2.cvtColor(image, cv2.COLOR_RGB2BGR),
                            [cv2.IMWRITE_JPEG_QUALITY, 100])
                records.append({
                    "image": name, "subject": 9, "action": action, "subaction": subaction, "image_id": image_id,
                    "camera_id": camera_id, "joints_2d": camera.project(joints),
                    "joints_3d_camera": camera.world_to_camera(joints) * 1000.0,
                    "joints_vis": np.ones((17, 3)), "camera": _camera_record(camera), "source": "h36m",
                    "center": np.array([10.0, 10.0]), "scale": np.array([1.0, 1.0]),
                })
    records.append(dict(records[0], camera_id=1, image_id=99))  # a frame only one camera has: dropped
    (root / "annot").mkdir()
    with open(root / "annot" / "h36m_validation.pkl", "wb") as f:
        pickle.dump(records, f, protocol=2)
    return root, truth


def test_converts_official_layout(tmp_path, dataset, rig):
    root, truth = dataset
    out = tmp_path / "bag"
    assert main(["convert", "h36m", "--root", str(root), "--out", str(out), "--storage", "mcap", "--quiet"]) == 0
    with BagReader(out) as reader:
        frames = list(reader.frames())
        bag_rig = reader.rig
    assert len(frames) == 2 * len(FRAMES)
    assert bag_rig.names == rig.names
    for got, want in zip(bag_rig, rig):
        np.testing.assert_allclose(got.K, want.K)
        np.testing.assert_allclose(got.R, want.R)
        np.testing.assert_allclose(got.t, want.t, atol=1e-12)
        np.testing.assert_allclose(got.dist, want.dist)
        assert got.dist_model == "h36m"
    keys = sorted(truth)
    for frame, key in zip(frames, keys):
        np.testing.assert_allclose(frame.joints_3d, truth[key], atol=1e-9)
        np.testing.assert_allclose(frame.keypoints_2d, rig.project(truth[key]), atol=1e-9)
        assert frame.metadata["subject"] == "S9" and frame.metadata["subaction"] == key[1]
        assert frame.metadata["action"] == {2: "Directions", 15: "Walking"}[key[0]]
        assert frame.images[0].shape == (rig[0].height, rig[0].width, 3)
    stamps = [f.stamp_ns for f in frames]
    assert stamps[1] - stamps[0] == 100_000_000  # 5 frames at 50 fps
    assert stamps[3] - stamps[2] == 1_000_000_000  # the next sequence starts 1 s later
    assert np.all(np.diff(stamps) > 0)


def test_max_frames_actions_and_subject_choice(tmp_path, dataset):
    root, _ = dataset
    annotation = root / "annot" / "h36m_validation.pkl"
    assert convert_h36m(root, annotation, tmp_path / "a", actions=[15], max_frames=2) == 2
    with BagReader(tmp_path / "a") as reader:
        assert {f.metadata["action"] for f in reader.frames()} == {"Walking"}
    with pytest.raises(MvposeError, match="no records for subject 11"):
        convert_h36m(root, annotation, tmp_path / "b", subject=11)


def test_restricted_unpickler_refuses_code(tmp_path):
    class Sneaky:
        def __reduce__(self):
            return (print, ("this must never run",))

    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps([{"image": Sneaky()}]))
    with pytest.raises(MvposeError, match=r"builtins.print.*refusing"):
        load_annotations(path)
    path.write_bytes(b"\x80\x04not a pickle")
    with pytest.raises(MvposeError, match="not a readable pickle"):
        load_annotations(path)
    path.write_bytes(pickle.dumps({"a": 1}))
    with pytest.raises(MvposeError, match="list of records"):
        load_annotations(path)


def test_missing_image_is_named(tmp_path, dataset):
    root, _ = dataset
    records = load_annotations(root / "annot" / "h36m_validation.pkl")
    records[5] = dict(records[5], image="nowhere/missing.jpg")
    annotation = tmp_path / "broken.pkl"
    annotation.write_bytes(pickle.dumps(records, protocol=4))
    with pytest.raises(MvposeError, match="missing.jpg' is missing"):
        convert_h36m(root, annotation, tmp_path / "bag")
