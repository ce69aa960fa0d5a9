"""The real pose2sim clip through the whole graph: convert video -> mvpose run (BlazePose + RPSM) -> mvpose quality."""

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")
pytest.importorskip("mediapipe", reason="mediapipe is not installed (pip install .[blazepose])")

from test_graph_run import free_domain  # noqa: E402

from mvpose_ros.cli import main  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
CLIP = REPO.parent / "shared" / "data" / "video" / "pose2sim_single"
FRAMES = 8


@pytest.fixture(scope="module")
def clip_bag(tmp_path_factory):
    if not CLIP.is_dir():
        pytest.skip(f"the real clip is not at {CLIP} (../shared missing)")
    bag = tmp_path_factory.mktemp("real_clip") / "bag"
    assert main(["convert", "video", "--calibration", str(REPO / "mvpose_ros" / "data" / "rigs" /
                                                         "pose2sim_single.yaml"),
                 "--videos", *[str(CLIP / f"cam0{i}.mp4") for i in range(1, 5)], "--max-frames", str(FRAMES),
                 "--out", str(bag), "--quiet"]) == 0
    return bag


def test_blazepose_rpsm_graph_on_the_real_clip_gives_sane_poses(clip_bag, tmp_path, monkeypatch, capsys):
    from rosbags.rosbag2 import Reader

    from mvpose_ros.io.bag_schema import typestore
    from mvpose_ros.ros.heatmap_msgs import image_to_heatmaps

    record = tmp_path / "out"
    free_domain(monkeypatch, "real_clip_graph")
    assert main(["run", "--config", str(REPO / "config" / "graph_real_video.yaml"), "--bag", str(clip_bag),
                 "--record", str(record), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["frames_in"] == FRAMES and summary["method"] == "rpsm"
    assert summary["poses_out"] == FRAMES, json.dumps(summary["sync"])  # no set dropped
    with Reader(record) as reader:
        conn = next(c for c in reader.connections if c.topic == "/cam_1/heatmaps")
        msg = typestore().deserialize_cdr(next(raw for _, _, raw in reader.messages([conn])), conn.msgtype)
    maps = image_to_heatmaps(msg, conn.topic, 17)
    assert maps.shape == (17, 192, 108) and 0.5 < maps.max() <= 1.0  # BlazePose peaks, amplitude = visibility

    quality_dir = tmp_path / "quality"
    assert main(["quality", str(record), "--input", str(clip_bag), "--json", "--out", str(quality_dir)]) == 0
    quality = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert quality["frames"] == FRAMES and quality["pose_rate"] == 1.0
    # plain DLT reprojects with a median of ~18 px on this clip; a wrong rig or image decoding gives > 80 px
    assert 0 < quality["reprojection_px_median"] < 20.0
    assert np.isfinite(quality["bone_length_std_mm_median"]) and quality["bone_length_std_mm_median"] < 50.0
    assert (quality_dir / "quality.json").is_file()
