"""fusion_node's heatmap sources: seeded corruption (same draws as offline evaluation), BlazePose, the fuser cache."""

import json
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import yaml

from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.heatmaps.corruption import CORRUPTION_PRESETS, Corruption, corruption_preset
from mvpose_ros.core.heatmaps.grid import heatmap_camera, render_ground_truth
from mvpose_ros.errors import MvposeError
from mvpose_ros.stages.heatmap_sources import FUSE_FLOOR, HEATMAP_SOURCES, EpipolarFuser, camera_key, image_rgb8

GRID = (32, 32)


def grid_rig(name="h36m_S9"):
    return [heatmap_camera(c, *GRID) for c in load_shipped_rig(name)]


def test_presets_and_sources_are_the_parameter_choices():
    from mvpose_ros.ros.graph_params import FUSION_PARAMS

    specs = {s.name: s for s in FUSION_PARAMS}
    assert tuple(specs["corruption"].choices) == CORRUPTION_PRESETS
    assert "blazepose" in tuple(specs["source"].choices) == HEATMAP_SOURCES
    assert all(specs[n].description for n in ("corruption", "corruption_seed", "min_confidence"))
    assert corruption_preset("realistic", 7) == Corruption.realistic(7)
    assert not corruption_preset("none", 7).active
    with pytest.raises(MvposeError, match="corruption preset"):
        corruption_preset("heavy")


def test_image_rgb8_converts_each_encoding_and_names_the_topic():
    rgb = np.random.default_rng(0).integers(0, 256, (4, 5, 3), dtype=np.uint8)
    assert np.array_equal(image_rgb8(rgb, "rgb8"), rgb)
    assert np.array_equal(image_rgb8(rgb[..., ::-1], "bgr8"), rgb)
    assert np.array_equal(image_rgb8(np.dstack([rgb, np.full((4, 5), 9, np.uint8)]), "rgba8"), rgb)
    assert image_rgb8(rgb[..., :1], "mono8").shape == (4, 5, 3)
    with pytest.raises(MvposeError, match="/cam_0/sync/image_raw"):
        image_rgb8(rgb.astype(np.uint16), "16UC3", "/cam_0/sync/image_raw")


def test_fuser_cache_keys_on_distortion_and_stays_bounded():
    cams = grid_rig()[:2]
    joints = np.random.default_rng(1).normal([0.0, 0.0, 1.0], 0.3, (17, 3))  # in front of the S9 cameras
    maps = render_ground_truth(joints, cams, 1.5)
    fuser = EpipolarFuser("sum", cache_size=2)
    first = fuser.layer(cams)
    assert fuser.layer(cams) is first
    bent = [replace(cams[0], dist=np.asarray(cams[0].dist) + 0.05), cams[1]]
    assert camera_key(bent[0]) != camera_key(cams[0])
    assert fuser.layer(bent) is not first  # the distortion is part of the key
    fuser.layer(list(reversed(cams)))
    assert len(fuser._layers) == 2  # bounded: the least recently used (cams) went
    assert fuser.layer(cams) is not first
    fused = fuser(maps, cams)
    assert fused.shape == maps.shape and np.isfinite(fused).all()
    with pytest.raises(MvposeError, match="cache_size"):
        EpipolarFuser("sum", cache_size=0)


def test_fuser_flushes_subnormal_tails():
    cams = grid_rig()[:2]
    maps = np.full((2, 17, GRID[1], GRID[0]), 1e-39, np.float32)  # subnormal float32 everywhere
    maps[:, :, 10, 10] = 1.0
    maps[:, :, 11, 10] = FUSE_FLOOR / 2
    fused = EpipolarFuser("sum")(maps, cams)
    tiny = np.finfo(np.float32).tiny
    assert not np.any((fused != 0) & (np.abs(fused) < tiny))
    assert np.array_equal(EpipolarFuser("sum")(np.where(maps < FUSE_FLOOR, 0, maps), cams), fused)


def test_blazepose_source_without_mediapipe_exits_2_naming_the_parameter(tmp_path):
    fake = tmp_path / "mediapipe"
    fake.mkdir()
    (fake / "__init__.py").write_text("raise ImportError('mediapipe hidden by this test')\n")
    env = dict(os.environ, PYTHONPATH=f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    pytest.importorskip("rclpy")
    result = subprocess.run([sys.executable, "-m", "mvpose_ros.ros.nodes.fusion_node", "--ros-args", "-p",
                             "source:=blazepose"], capture_output=True, text=True, timeout=180, env=env)
    assert result.returncode == 2, result.stderr
    line = result.stderr.strip().splitlines()[-1]
    assert "parameter 'source'" in line and "pip install .[blazepose]" in line


def test_corruption_on_another_source_is_a_parameter_error(tmp_path):
    pytest.importorskip("rclpy")
    result = subprocess.run([sys.executable, "-m", "mvpose_ros.ros.nodes.fusion_node", "--ros-args", "-p",
                             "source:=blazepose", "-p", "corruption:=realistic"], capture_output=True, text=True,
                            timeout=180)
    assert result.returncode == 2 and "parameter 'corruption'" in result.stderr


def test_graph_with_corruption_gives_the_offline_heatmaps_and_mpjpe(tmp_path, monkeypatch):
    pytest.importorskip("rclpy")
    from rosbags.rosbag2 import Reader
    from test_graph_processes import write_bag
    from test_graph_run import free_domain

    from mvpose_ros.core.evaluation.methods import EvalOptions, evaluate
    from mvpose_ros.core.evaluation.metrics import mpjpe
    from mvpose_ros.core.heatmaps.corruption import render_corrupted
    from mvpose_ros.core.pose3d.limb_priors import LimbPriors
    from mvpose_ros.core.pose3d.pictorial import RpsmConfig
    from mvpose_ros.io.bag_reader import BagReader
    from mvpose_ros.io.bag_schema import typestore
    from mvpose_ros.ros.graph import run_graph
    from mvpose_ros.ros.heatmap_msgs import image_to_heatmaps

    bag, record, frames, seed = tmp_path / "scene", tmp_path / "out", 6, 5
    write_bag(bag, frames)
    config = tmp_path / "graph.yaml"
    config.write_text(yaml.safe_dump({
        "fusion_node": {"ros__parameters": {"heatmap_width": 48, "heatmap_height": 48, "sigma": 2.0,
                                            "corruption": "realistic", "corruption_seed": seed,
                                            "status_period": 0.1}},
        "rpsm_node": {"ros__parameters": {"method": "rpsm", "bins": 8, "passes": 2}}}))
    free_domain(monkeypatch, "fusion_sources")
    summary = run_graph(config, bag, record)
    assert summary["poses_out"] == frames

    corruption = Corruption.realistic(seed)
    with BagReader(bag) as reader:
        rig, bag_frames = reader.rig, list(reader.frames())
    with Reader(record) as rec:
        conns = {c.topic: c for c in rec.connections}
        recorded = {}
        for v in range(len(rig)):
            conn = conns[f"/cam_{v}/heatmaps"]
            for _, _, raw in rec.messages([conn]):
                msg = typestore().deserialize_cdr(raw, conn.msgtype)
                stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                recorded.setdefault(stamp, {})[v] = image_to_heatmaps(msg, conn.topic, 17)
        status = [json.loads(typestore().deserialize_cdr(raw, c.msgtype).data)
                  for c in [conns["/heatmaps/status"]] for _, _, raw in rec.messages([c])][-1]
    assert status["corruption"] == "realistic" and status["corruption_seed"] == seed
    differs = 0
    for frame in bag_frames:
        offline = render_corrupted(frame.joints_3d, list(rig), (48, 48), 2.0, corruption, frame.stamp_ns)
        graph = np.stack([recorded[frame.stamp_ns][v] for v in range(len(rig))])
        np.testing.assert_allclose(graph, offline, atol=1e-4)
        clean = render_ground_truth(frame.joints_3d, [heatmap_camera(c, 48, 48) for c in rig], 2.0)
        differs += not np.allclose(graph, clean, atol=1e-3)
    assert differs >= frames // 2  # the corruption really changed the maps

    options = EvalOptions(methods=("rpsm",), heatmap_size=(48, 48), sigma=2.0, corruption=corruption,
                          config=RpsmConfig(bins=8, passes=2))
    result = evaluate(bag_frames, rig, options, LimbPriors.default())
    offline_mm = 1000 * mpjpe(result.predictions["rpsm"], result.gt)
    assert summary["mpjpe_mm"] == pytest.approx(offline_mm, abs=0.5)
