"""BlazePose detector on the real Pose2Sim clip, H36M17 mapping, detections -> heatmaps."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from mvpose_ros.core.detectors.blazepose import image_to_grid, iter_video_frames, keypoints_to_heatmaps
from mvpose_ros.core.heatmaps.maps import argmax_subpixel
from mvpose_ros.core.skeleton import H36M17
from mvpose_ros.errors import MvposeError

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
VIDEO = SHARED / "data" / "video" / "pose2sim_single"
HAS_MEDIAPIPE = importlib.util.find_spec("mediapipe") is not None


def test_heatmaps_peak_at_keypoints_with_confidence_amplitude():
    rng = np.random.default_rng(3)
    kp = rng.uniform([50, 100], [1000, 1800], size=(2, 17, 2))  # (V, J, 2) image px of a 1080x1920 view
    conf = rng.uniform(0.3, 1.0, size=(2, 17))
    conf[1, 4] = np.nan
    maps = keypoints_to_heatmaps(kp, conf, (1080, 1920), (108, 192), sigma=2.0)
    assert maps.shape == (2, 17, 192, 108) and maps.dtype == np.float32
    uv, peak = argmax_subpixel(maps)
    expected = image_to_grid(kp, (1080, 1920), (108, 192))
    ok = np.isfinite(conf)
    assert np.abs(uv - expected)[ok].max() < 0.05
    # the highest pixel is within 0.71 px of the peak: between exp(-0.5 / (2 sigma^2)) and 1 of the amplitude
    assert np.all(peak[ok] <= conf[ok] + 1e-6) and np.all(peak[ok] >= 0.93 * conf[ok])
    assert maps[1, 4].max() == 0.0  # NaN confidence: empty map


def test_grid_keeps_pixel_centres():
    corners = np.array([[-0.5, -0.5], [1079.5, 1919.5]])
    assert np.allclose(image_to_grid(corners, (1080, 1920), (54, 96)), [[-0.5, -0.5], [53.5, 95.5]])
    with pytest.raises(MvposeError, match="keypoints must be"):
        keypoints_to_heatmaps(np.zeros((17, 2)), np.zeros(16), (10, 10), (5, 5))


def test_missing_mediapipe_names_the_extra(monkeypatch):
    from mvpose_ros.core.detectors import blazepose

    monkeypatch.setitem(sys.modules, "mediapipe", None)  # makes `import mediapipe` raise ImportError
    monkeypatch.setitem(sys.modules, "mediapipe.python", None)
    monkeypatch.setitem(sys.modules, "mediapipe.python.solutions", None)
    with pytest.raises(MvposeError, match=r"pip install \.\[blazepose\]"):
        blazepose.BlazePoseDetector()


@pytest.fixture(scope="module")
def frames():
    if not VIDEO.exists():
        pytest.skip(f"real clip missing: {VIDEO} (the shared data folder is not next to the repository)")
    if not HAS_MEDIAPIPE:
        pytest.skip("mediapipe is not installed (pip install .[blazepose])")
    picked = {}
    for k, images in enumerate(iter_video_frames([VIDEO / "cam01.mp4", VIDEO / "cam03.mp4"])):
        if k in (0, 80):
            picked[k] = images
        if k >= 80:
            break
    return picked


def test_detects_the_person_with_plausible_joints(frames):
    from mvpose_ros.core.detectors.blazepose import BlazePoseDetector

    j = {name: H36M17.index(name) for name in ("head", "neck_nose", "l_ankle", "r_ankle", "pelvis", "thorax")}
    with BlazePoseDetector() as detector:
        for images in frames.values():
            for image in images:
                det = detector.detect(image)
                h, w = image.shape[:2]
                assert det.found and det.landmarks.shape == (33, 2) and det.keypoints.shape == (17, 2)
                kp = det.keypoints
                assert np.all((kp >= -0.5) & (kp <= (w - 0.5, h - 0.5)))
                assert kp[j["head"], 1] < kp[j["thorax"], 1] < kp[j["pelvis"], 1]  # image v grows downwards
                assert kp[j["pelvis"], 1] < min(kp[j["l_ankle"], 1], kp[j["r_ankle"], 1])
                assert np.median(det.confidence) > 0.5
                body = np.ptp(kp[:, 1])
                assert 0.25 * h < body < h  # a standing adult fills a good part of a portrait view
                assert np.allclose(kp[H36M17.index("pelvis")], det.landmarks[[23, 24]].mean(axis=0))


def test_blank_image_finds_nobody(frames):
    from mvpose_ros.core.detectors.blazepose import BlazePoseDetector

    with BlazePoseDetector() as detector:
        det = detector.detect(np.full((480, 320, 3), 127, np.uint8))
        assert not det.found and np.all(det.confidence == 0) and np.isnan(det.keypoints).all()
        with pytest.raises(MvposeError, match="uint8 RGB"):
            detector.detect(np.zeros((10, 10), np.uint8))


def test_heatmap_source_peaks_at_detections(frames):
    from mvpose_ros.core.calibration import load_shipped_rig
    from mvpose_ros.core.detectors.blazepose import BlazePoseHeatmapSource
    from mvpose_ros.core.heatmaps.grid import heatmap_camera

    rig = load_shipped_rig("pose2sim_single").subset(["cam01", "cam03"])
    grids = [heatmap_camera(c, 54, 96) for c in rig]
    source = BlazePoseHeatmapSource(min_confidence=0.5)
    try:
        maps = source(frames[0], grids, sigma=1.5)
    finally:
        source.close()
    points, conf = source.last
    assert maps.shape == (2, 17, 96, 54)
    uv, peak = argmax_subpixel(maps)
    strong = conf >= 0.5
    assert strong.sum() > 20 and np.all(maps[~strong].max(axis=(-2, -1)) == 0)
    expected = np.stack([image_to_grid(points[v], (im.shape[1], im.shape[0]), (54, 96))
                         for v, im in enumerate(frames[0])])  # cam03 is 1088 px wide
    inside = strong & np.all((expected > 1) & (expected < (52, 94)), axis=-1)
    assert np.abs(uv - expected)[inside].max() < 0.05


@pytest.fixture(scope="module")
def real_bag(tmp_path_factory, frames):
    """Two frames of all four real views in an mvpose dataset bag."""
    from mvpose_ros.core.calibration import load_shipped_rig
    from mvpose_ros.io.bag_writer import BagWriter

    rig = load_shipped_rig("pose2sim_single")
    path = tmp_path_factory.mktemp("real") / "clip"
    videos = [VIDEO / f"cam0{i}.mp4" for i in range(1, 5)]
    with BagWriter(path, rig, with_3d=False) as writer:
        for k, images in enumerate(iter_video_frames(videos)):
            if k in (0, 20):
                writer.write_frame(1_000_000_000 + k * 16_666_667, images)
            if k >= 20:
                break
    return path


def test_detect_cli_then_quality(real_bag, tmp_path, capsys):
    import json

    from mvpose_ros.cli import main

    det, poses = tmp_path / "det.npz", tmp_path / "poses"
    assert main(["detect", str(real_bag), "--out", str(det), "--poses", str(poses), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == 2 and summary["pose_rate"] == 1.0 and summary["detection_rate"] > 0.8
    with np.load(det) as data:
        assert data["keys"].shape == (8, 2) and data["points"].shape == (8, 17, 2)
    assert main(["quality", str(poses), "--input", str(real_bag), "--cache", str(det), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["detections"] == "blazepose" and report["frames"] == 2
    assert report["reprojection_px_median"] < 30.0  # views that agree on a standing person: tens of px at most
    assert report["bone_length_std_mm_median"] < 60.0
    assert main(["detect", str(real_bag), "--out", str(det), "--poses", str(poses)]) == 2  # exists already
