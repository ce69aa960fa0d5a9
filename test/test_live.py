"""`mvpose live`: camera nodes + the graph in one process, video files standing in for the cameras.

A rendered 4-camera scene written as video files runs through the shipped small network (fast); the
shared real 4-camera clip runs through the live configuration itself (BlazePose), when MediaPipe and
../shared are there.
"""

import json

import cv2
import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

from mvpose_ros.cli import main  # noqa: E402
from mvpose_ros.errors import MvposeError  # noqa: E402

REPO_CONFIG = "config/graph_live.yaml"


def write_scene_videos(folder, frames=20, fps=10.0):
    """The shipped motion through the H36M S9 cameras at 1/4 size, one MJPG video per camera, and the rig."""
    from mvpose_ros.core.calibration import save_rig
    from mvpose_ros.io.synthetic import SyntheticScene, load_motion, resolve_rig

    rig = resolve_rig("h36m:S9").scaled(0.25)
    save_rig(rig, folder / "rig.yaml")
    scene = SyntheticScene(rig, load_motion())
    writers = [cv2.VideoWriter(str(folder / f"cam{i}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), fps,
                               (c.width, c.height)) for i, c in enumerate(rig)]
    for frame in scene.frames(frames, stride=5):
        for writer, rgb in zip(writers, frame.images):
            writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    for writer in writers:
        writer.release()
    return folder / "rig.yaml", [str(folder / f"cam{i}.avi") for i in range(len(rig))]


def free_domain(monkeypatch, name):
    from test_graph_run import free_domain as claim

    claim(monkeypatch, name)


def test_live_files_through_the_graph_with_the_network(tmp_path, monkeypatch, capsys):
    from test_sync_node import REPO

    rig, videos = write_scene_videos(tmp_path)
    config = tmp_path / "live.yaml"
    model = REPO / "mvpose_ros" / "data" / "models" / "fusion_small_h36m.pt"
    network = f"source: network\n    checkpoint: {model}\n    input_width: 128\n    input_height: 128"  # its input
    config.write_text((REPO / REPO_CONFIG).read_text().replace("source: blazepose", network))
    free_domain(monkeypatch, "live_network")
    assert main(["live", "--config", str(config), "--rig", str(rig), "--cameras", *videos,
                 "--record", str(tmp_path / "session"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    cams = summary["cameras"]
    assert sorted(cams) == ["cam_0", "cam_1", "cam_2", "cam_3"]
    assert all(c["published"] == 20 and c["reconnects"] == 0 and c["state"] == "stopped" for c in cams.values())
    # the files start together: their sets have no spread, each camera's capture stamps step at 10 fps
    assert summary["sync"]["sets_emitted"] >= 2 and summary["sync"]["last_skew_s"] == 0.0
    assert summary["poses_out"] == summary["sync"]["sets_emitted"] and summary["latency_ms_median"] > 0
    assert summary["source"] == "network" and summary["sync"]["slop_s"] == pytest.approx(0.05)
    from rosbags.rosbag2 import Reader

    with Reader(tmp_path / "session") as reader:  # the recording holds cameras, rig and poses
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts["/rig/calibration"] == 1 and counts["/human_pose_3d"] == summary["poses_out"]
    assert counts["/cam_2/image_raw/compressed"] >= summary["poses_out"] and counts["/cam_2/camera_info"] >= 1


def test_live_refuses_bad_sources_and_options(tmp_path, capsys):
    assert main(["live", "--rig", "h36m_S9", "--cameras", str(tmp_path / "missing.mp4")]) == 2
    assert "missing.mp4" in capsys.readouterr().err
    assert main(["live", "--rig", "h36m_S9", "--cameras", "/dev/video0", "--duration", "0"]) == 2
    assert "--duration" in capsys.readouterr().err
    from mvpose_ros.ros.live import run_live

    with pytest.raises(MvposeError, match="--rig-cameras"):
        run_live(None, "h36m_S9", ["/dev/video0", "/dev/video1"], ["a"])


def test_live_on_the_shared_real_clip_with_blazepose(shared_dir, monkeypatch, capsys):
    pytest.importorskip("mediapipe", reason="MediaPipe is not installed (pip install .[blazepose])")
    from test_sync_node import REPO

    clip = shared_dir / "data" / "video" / "pose2sim_single"
    free_domain(monkeypatch, "live_blazepose")
    assert main(["live", "--rig", str(REPO / "mvpose_ros" / "data" / "rigs" / "pose2sim_single.yaml"), "--cameras",
                 *[str(clip / f"cam0{i}.mp4") for i in range(1, 5)], "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert all(c["published"] == 100 and c["camera_info"] == "as calibrated" for c in summary["cameras"].values())
    assert summary["source"] == "blazepose" and summary["sync"]["last_skew_s"] == 0.0
    assert summary["poses_out"] >= 1 and summary["rpsm_dropped"] == {}
    assert np.isfinite(summary["latency_ms_median"])
