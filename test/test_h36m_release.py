"""Raw Human3.6M (the release layout: videos + D3_Positions CDF) to bags, on a small release the test writes.

The fixture is written with cdflib's own CDF writer (the format the dataset ships) and OpenCV's mp4 writer:
real motion (the shipped S11 clip) as the 32-joint mocap layout, rendered through the subject's cameras.
"""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from mvpose_ros.cli import main
from mvpose_ros.core.calibration import load_shipped_rig, save_rig
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.bag_reader import BagReader
from mvpose_ros.io.h36m_raw import H36M32_TO_H36M17, convert_h36m_release, read_d3_positions
from mvpose_ros.io.render import render_view
from mvpose_ros.io.synthetic import load_motion

cdflib = pytest.importorskip("cdflib", reason="cdflib (the h36m extra) is not installed")
from cdflib.cdfwrite import CDF  # noqa: E402

SCALE = 0.2


def write_pose_cdf(path: Path, joints_mm: np.ndarray, variable: str = "Pose") -> np.ndarray:
    """A D3_Positions file: (1, F, 96) doubles, the 17 joints at their 32-joint slots, the others far away."""
    frames = len(joints_mm)
    full = np.full((frames, 32, 3), 5.0e4) + np.arange(32)[None, :, None]  # unused joints: obviously wrong
    full[:, list(H36M32_TO_H36M17)] = joints_mm
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = CDF(str(path))
    spec = {"Variable": variable, "Data_Type": CDF.CDF_DOUBLE, "Num_Elements": 1, "Rec_Vary": True,
            "Dim_Sizes": [frames, 96]}
    writer.write_var(spec, var_attrs={}, var_data=full.reshape(1, frames, 96))
    writer.close()
    return full


def write_videos(folder: Path, take: str, rig, joints_m: np.ndarray) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for camera in rig:
        writer = cv2.VideoWriter(str(folder / f"{take}.{camera.name}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 50.0,
                                 (camera.width, camera.height))
        assert writer.isOpened()
        for joints in joints_m:
            writer.write(cv2.cvtColor(render_view(camera, joints), cv2.COLOR_RGB2BGR))
        writer.release()


@pytest.fixture(scope="module")
def release(tmp_path_factory) -> dict:
    """S9 with 'Walking 1' (12 poses, 13 video frames) and 'Eating' (8 poses, 6 video frames); a 0.2 rig."""
    root = tmp_path_factory.mktemp("h36m_release")
    rig = load_shipped_rig("h36m_S9").scaled(SCALE)
    rig_file = root / "rig_S9_small.yaml"
    save_rig(rig, rig_file)
    motion = load_motion("builtin").joints  # (500, 17, 3) metres
    takes = {"Walking 1": (motion[0:12], 13), "Eating": (motion[100:108], 6)}
    for take, (joints, video_frames) in takes.items():
        write_pose_cdf(root / "S9" / "MyPoseFeatures" / "D3_Positions" / f"{take}.cdf", joints * 1000.0)
        extra = motion[len(joints):len(joints) + 1] if video_frames > len(joints) else np.empty((0, 17, 3))
        write_videos(root / "S9" / "Videos", take, rig, np.concatenate([joints, extra])[:video_frames])
    return {"root": root, "rig": rig, "rig_file": rig_file, "takes": takes}


def test_cdflib_round_trip_and_the_32_to_17_selection(tmp_path):
    motion = load_motion("builtin").joints[:5]
    path = tmp_path / "Walking.cdf"
    full = write_pose_cdf(path, motion * 1000.0)
    raw = cdflib.CDF(str(path)).varget("Pose")
    assert raw.shape == (1, 5, 96) and np.array_equal(raw.reshape(5, 32, 3), full)
    np.testing.assert_allclose(read_d3_positions(path), motion, atol=1e-12)  # mm -> m, H36M17 order


def test_release_to_bags_with_stride_and_actions(release, tmp_path):
    out = tmp_path / "bags"
    counts = convert_h36m_release(release["root"], out, stride=2, calibration=release["rig_file"], image_format="raw")
    # Walking 1: frames 0, 2, ..., 10 (12 poses); Eating: 0, 2, 4 (6 video frames < 8 poses).
    assert counts == {"S9": 6 + 3}
    with BagReader(out / "S9") as reader:
        frames = list(reader.frames())
        assert reader.rig.names == release["rig"].names
    # Takes in name order: Eating, then Walking 1; stamps 2 / 50 s apart within a take, 1 s between takes.
    assert [f.metadata["take"] for f in frames] == ["Eating"] * 3 + ["Walking 1"] * 6
    assert [f.metadata["action"] for f in frames[:1] + frames[-1:]] == ["Eating", "Walking"]
    assert frames[-1].metadata["subaction"] == "1" and frames[0].metadata["subaction"] == ""
    assert frames[0].metadata["fps"] == 25.0 and frames[0].metadata["stride"] == 2
    stamps = np.array([f.stamp_ns for f in frames])
    assert np.all(np.diff(stamps[:3]) == 40_000_000) and np.all(np.diff(stamps[3:]) == 40_000_000)
    assert stamps[3] - stamps[2] == 1_000_000_000
    eating, walking = release["takes"]["Eating"][0], release["takes"]["Walking 1"][0]
    expected = np.concatenate([eating[0:6:2], walking[0:12:2]])
    np.testing.assert_allclose(np.stack([f.joints_3d for f in frames]), expected, atol=1e-9)
    # The images are the videos' frames: the rendered body where the ground truth projects.
    for frame, joints in zip(frames, expected):
        for image, camera, uv in zip(frame.images, release["rig"], frame.keypoints_2d):
            clean = render_view(camera, joints)
            assert np.mean(np.abs(image.astype(int) - clean.astype(int))) < 6.0  # mp4 loss only
            np.testing.assert_allclose(uv, camera.project(joints), atol=1e-6)
    walking_only = convert_h36m_release(release["root"], tmp_path / "walk", actions=["walking"],
                                        calibration=release["rig_file"])
    assert walking_only == {"S9": 12}  # all 12 poses (13 video frames)
    assert convert_h36m_release(release["root"], tmp_path / "n", actions=["9", "Eating"], max_frames=2,
                                calibration=release["rig_file"]) == {"S9": 2}


def test_cli_release_and_eval(release, tmp_path, capsys):
    out = tmp_path / "bags"
    assert main(["convert", "h36m", "--root", str(release["root"]), "--out", str(out), "--subjects", "S9",
                 "--actions", "Walking", "--stride", "3", "--calibration", str(release["rig_file"]), "--quiet"]) == 0
    assert f"wrote 4 frames to {out / 'S9'}" in capsys.readouterr().err
    assert main(["eval", "--dataset", "h36m", str(out), "--method", "triangulation", "--json", "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == 4 and summary["table1_mm"]["triangulation"]["Walking"] is not None
    assert summary["unmapped_actions"] == []


def test_the_shipped_rig_is_the_default(release, tmp_path):
    """Full-size videos for the shipped S9 rig (1000 x 1002 / 1000 x 1000), one take of 2 frames."""
    root = tmp_path / "release"
    rig = load_shipped_rig("h36m_S9")
    joints = load_motion("builtin").joints[:2]
    write_pose_cdf(root / "S9" / "MyPoseFeatures" / "D3_Positions" / "Directions.cdf", joints * 1000.0)
    write_videos(root / "S9" / "Videos", "Directions", rig, joints)
    assert convert_h36m_release(root, tmp_path / "bags") == {"S9": 2}
    with BagReader(tmp_path / "bags" / "S9") as reader:
        assert reader.rig.names == rig.names
        assert [(c.width, c.height) for c in reader.rig] == [(c.width, c.height) for c in rig]
        np.testing.assert_allclose(reader.rig[0].K, rig[0].K)


def test_bad_cdf_and_layout_errors_name_the_file_and_variable(release, tmp_path):
    motion = load_motion("builtin").joints[:3] * 1000.0
    wrong = tmp_path / "wrong.cdf"
    write_pose_cdf(wrong, motion, variable="Angles")
    with pytest.raises(MvposeError, match=r"wrong\.cdf' has no variable 'Pose' \(variables: Angles\)"):
        read_d3_positions(wrong)
    good = tmp_path / "good.cdf"
    write_pose_cdf(good, motion)
    data = good.read_bytes()
    for name, content in (("empty", b""), ("garbage", bytes(range(256)) * 3), ("half", data[: len(data) // 2])):
        path = tmp_path / f"{name}.cdf"
        path.write_bytes(content)
        with pytest.raises(MvposeError, match=rf"{name}\.cdf"):
            read_d3_positions(path)
    short = tmp_path / "short.cdf"
    writer = CDF(str(short))
    writer.write_var({"Variable": "Pose", "Data_Type": CDF.CDF_DOUBLE, "Num_Elements": 1, "Rec_Vary": True,
                      "Dim_Sizes": [3, 51]}, var_attrs={}, var_data=np.zeros((1, 3, 51)))
    writer.close()
    with pytest.raises(MvposeError, match=r"short\.cdf': variable 'Pose' must hold 96 values"):
        read_d3_positions(short)
    with pytest.raises(MvposeError, match="missing.cdf' does not exist"):
        read_d3_positions(tmp_path / "missing.cdf")
    # A dimension count damaged to 2**31 - 1: cdflib would loop over it (billions of steps); the child is stopped.
    hang = bytearray(data)
    at = hang.find(b"Pose\x00") + 256  # the zVariable's num_dims, after its 256-byte name
    assert int.from_bytes(hang[at:at + 4], "big") == 2
    hang[at:at + 4] = (2**31 - 1).to_bytes(4, "big")
    (tmp_path / "hang.cdf").write_bytes(bytes(hang))
    with pytest.raises(MvposeError, match=r"hang\.cdf' is corrupt: reading variable 'Pose' took longer than 2 s"):
        read_d3_positions(tmp_path / "hang.cdf", timeout_s=2.0)
    # A take whose CDF is corrupt fails the conversion naming it; a take without its videos too.
    root = tmp_path / "release"
    (root / "S9" / "MyPoseFeatures" / "D3_Positions").mkdir(parents=True)
    (root / "S9" / "MyPoseFeatures" / "D3_Positions" / "Posing.cdf").write_bytes(b"\x00" * 64)
    with pytest.raises(MvposeError, match=r"take 'Posing' of S9 lacks video\(s\)"):
        convert_h36m_release(root, tmp_path / "o1", calibration=release["rig_file"])
    write_videos(root / "S9" / "Videos", "Posing", release["rig"], load_motion("builtin").joints[:2])
    with pytest.raises(MvposeError, match=r"Posing\.cdf' is corrupt or not a CDF"):
        convert_h36m_release(root, tmp_path / "o2", calibration=release["rig_file"])
    with pytest.raises(MvposeError, match="--subjects: S11 not in"):
        convert_h36m_release(root, tmp_path / "o3", subjects=["S11"])
    with pytest.raises(MvposeError, match="not a Human3.6M release folder"):
        convert_h36m_release(tmp_path / "nothing", tmp_path / "o4")
    with pytest.raises(MvposeError, match="no take of S9 matches"):
        convert_h36m_release(root, tmp_path / "o5", actions=["Smoking"], calibration=release["rig_file"])


def test_cli_h36m_options_of_the_other_layout_are_refused(release, tmp_path, capsys):
    assert main(["convert", "h36m", "--root", str(release["root"]), "--out", str(tmp_path / "o"),
                 "--subject", "9"]) == 2
    assert "--subjects" in capsys.readouterr().err
    images = tmp_path / "images_layout"
    images.mkdir()
    assert main(["convert", "h36m", "--root", str(images), "--out", str(tmp_path / "o2"), "--stride", "2"]) == 2
    assert "release layout" in capsys.readouterr().err


SHARED_CAMERAS = Path(__file__).resolve().parents[2] / "shared" / "data" / "cameras" / "h36m_cameras.json"


@pytest.mark.skipif(not SHARED_CAMERAS.is_file(), reason="shared/data/cameras/h36m_cameras.json not present")
def test_the_dataset_camera_json_gives_the_shipped_rig():
    from mvpose_ros.io.h36m_raw import release_rig

    for subject in ("S9", "S11"):
        from_json, shipped = release_rig(subject, SHARED_CAMERAS), release_rig(subject)
        assert from_json.names == shipped.names
        for a, b in zip(from_json, shipped):
            np.testing.assert_allclose(a.K, b.K, atol=1e-9)
            np.testing.assert_allclose(a.R, b.R, atol=1e-9)
            np.testing.assert_allclose(a.t, b.t, atol=1e-9)
