"""`mvpose convert video`: synchronized videos + calibration -> bag; real Pose2Sim clip and written test videos."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from mvpose_ros.cli import main
from mvpose_ros.core.calibration import load_rig, save_rig
from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.bag_reader import BagReader
from mvpose_ros.io.video import convert_videos

POSE2SIM = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "video" / "pose2sim_single"


def _frame(k: int, cam: int, width: int, height: int) -> np.ndarray:
    """A BGR test frame whose bright bar position encodes frame index k (robust to lossy codecs)."""
    image = np.full((height, width, 3), 30, np.uint8)
    x = 4 + 6 * k
    image[:, x:x + 4] = (255, 200 - 40 * cam, 40 * cam)
    return image


def _write_video(path: Path, frames: int, cam: int, width: int, height: int) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (width, height))
    if not writer.isOpened():
        pytest.skip("OpenCV here cannot write MJPG videos")
    for k in range(frames):
        writer.write(_frame(k, cam, width, height))
    writer.release()
    return path


def _bar_position(image_rgb: np.ndarray) -> int:
    column = image_rgb.astype(float).sum(axis=(0, 2))
    return int(round((np.argmax(column) - 4) / 6))


@pytest.fixture
def small_rig():
    K = [[60.0, 0, 31.5], [0, 60.0, 23.5], [0, 0, 1]]
    R = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    return CameraRig(tuple(Camera(K=K, R=R, t=[0.1 * i, 0, 3.0], width=64, height=48, name=f"c{i}")
                           for i in range(3)))


def test_videos_with_offsets(tmp_path, small_rig):
    videos = [_write_video(tmp_path / f"v{i}.avi", 8 + i, i, 64, 48) for i in range(3)]
    rig_file = save_rig(small_rig, tmp_path / "rig.yaml")[0]
    out = tmp_path / "bag"
    count, rig = convert_videos(rig_file, videos, out, offsets=[0, 1, 2], storage="mcap")
    assert count == 8  # each video has 8 frames left after its offset
    with BagReader(out) as reader:
        frames = list(reader.frames())
        assert reader.rig.names == small_rig.names
    assert len(frames) == 8
    for k, frame in enumerate(frames):
        assert frame.stamp_ns == round(k / 25.0 * 1e9)
        assert frame.joints_3d is None and frame.metadata["offsets"] == [0, 1, 2]
        for cam, image in enumerate(frame.images):
            assert image.shape == (48, 64, 3)
            assert _bar_position(image) == k + cam  # frame k of video i is its frame k + offset i
    # RGB in the bag: video 0's bar is BGR (255, 200, 0) -> RGB (0, 200, 255), so blue dominates.
    bar = frames[0].images[0][:, 4:8].reshape(-1, 3).mean(axis=0)
    assert bar[2] > 200 and bar[0] < 60


def test_max_frames_and_errors(tmp_path, small_rig):
    videos = [_write_video(tmp_path / f"v{i}.avi", 5, i, 64, 48) for i in range(3)]
    count, _ = convert_videos(small_rig, videos, tmp_path / "a", max_frames=2)
    assert count == 2
    with pytest.raises(MvposeError, match="got 2 videos for a calibration of 3 cameras"):
        convert_videos(small_rig, videos[:2], tmp_path / "b")
    with pytest.raises(MvposeError, match="offsets"):
        convert_videos(small_rig, videos, tmp_path / "c", offsets=[0, 1])
    with pytest.raises(MvposeError, match="does not exist"):
        convert_videos(small_rig, [videos[0], videos[1], tmp_path / "none.avi"], tmp_path / "d")
    with pytest.raises(MvposeError, match="no frame after offset 9"):
        convert_videos(small_rig, videos, tmp_path / "e", offsets=[0, 9, 0])
    wrong = _write_video(tmp_path / "wrong.avi", 5, 0, 80, 48)
    with pytest.raises(MvposeError, match=r"wrong.avi' is 80x48 but camera 'c2' is calibrated for 64x48"):
        convert_videos(small_rig, [videos[0], videos[1], wrong], tmp_path / "f")


def test_pose2sim_clip(tmp_path):
    calibration = POSE2SIM / "Calib.qca.txt"
    if not calibration.is_file():
        pytest.skip(f"real clip {POSE2SIM} is absent")
    videos = [str(POSE2SIM / f"cam0{i}.mp4") for i in range(1, 5)]
    out = tmp_path / "bag"
    code = main(["convert", "video", "--calibration", str(calibration), "--videos", *videos, "--out", str(out),
                 "--max-frames", "2", "--offsets", "0,0,3,0", "--quiet", "--raw-images"])  # pixel-exact
    assert code == 0
    calibrated = load_rig(calibration)
    with BagReader(out) as reader:
        frames = list(reader.frames())
        rig = reader.rig
    assert len(frames) == 2
    for i, video in enumerate(videos):
        capture = cv2.VideoCapture(video)
        for _ in range(3 if i == 2 else 0):
            capture.grab()
        ok, first = capture.read()
        capture.release()
        assert ok
        height, width = first.shape[:2]
        # The bag's rig has the videos' sizes (cam01/02 are encoded 1080 wide from a 1088-wide calibration) ...
        assert (rig[i].width, rig[i].height) == (width, height)
        np.testing.assert_array_equal(rig[i].K, calibrated[i].K)
        # ... and every image matches its camera in the bag's rig, pixel for pixel with the decoded video.
        assert frames[0].images[i].shape == (rig[i].height, rig[i].width, 3)
        np.testing.assert_array_equal(frames[0].images[i], cv2.cvtColor(first, cv2.COLOR_BGR2RGB))
    assert frames[1].stamp_ns == round(1e9 / 60)
