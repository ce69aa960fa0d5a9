"""The network source on person crops placed without ground truth, its fusion choice, the occluded-joint JDR,
and the epipolar operators kept per crop pair."""

import copy
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from mvpose_ros.cli import main
from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.evaluation.methods import EvalOptions, evaluate, summary
from mvpose_ros.core.fusion.checkpoints import load_checkpoint
from mvpose_ros.core.fusion.geometric import EpipolarFusion
from mvpose_ros.core.fusion.inputs import CropSpec, person_boxes
from mvpose_ros.core.pose3d.limb_priors import LimbPriors
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.bag_reader import BagReader
from mvpose_ros.io.synthetic import load_motion
from mvpose_ros.stages.evaluation_stage import SHIPPED_CHECKPOINT, build_evaluation_stage
from mvpose_ros.stages.heatmap_sources import SetHeatmapSource
from mvpose_ros.stages.person_crops import snap_boxes

litert = pytest.mark.skipif(importlib.util.find_spec("ai_edge_litert") is None
                            or importlib.util.find_spec("mediapipe") is None,
                            reason="BlazePose's person detector needs ai-edge-litert and mediapipe's model")
FRAMES = 8


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    """torch's OpenMP workers spin-wait for a core the other CI jobs hold: with 2 busy processes on the 2
    cores this file took 278 s with torch's default threads and 38 s with one (21 s unloaded)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    """8 frames 2 apart (25 sets/s of the 50 Hz clip), H36M S9 cameras at 0.3 (300 px), 4 occluding pillars."""
    out = tmp_path_factory.mktemp("network_crops") / "bag"
    assert main(["convert", "synthetic", "--frames", str(FRAMES), "--stride", "2", "--scale", "0.3",
                 "--occluders", "4", "--seed", "3", "--raw-images", "--out", str(out), "--quiet"]) == 0
    return out


def _eval(bag: Path, capsys, *options: str) -> dict:
    assert main(["eval", "--dataset", "h36m", str(bag), "--json", "--quiet", "--method", "triangulation",
                 *options]) == 0
    return json.loads(capsys.readouterr().out)


@litert
def test_crops_without_ground_truth_beat_the_whole_image_resize(bag, capsys):
    whole = _eval(bag, capsys, "--source", "network", "--crop", "whole")
    detector = _eval(bag, capsys, "--source", "network", "--crop", "detector")
    tracked = _eval(bag, capsys, "--source", "network", "--crop", "tracked")
    truth = _eval(bag, capsys, "--source", "network", "--crop", "ground_truth")
    assert detector["options"]["crop"] == "detector" and tracked["options"]["fusion"] == "learned"
    # Measured on this bag: whole 10.7, detector 63.1, tracked 61.0, ground-truth crops 78.6 (JDR %, Average);
    # MPJPE after triangulation 944, 162, 166, 103 mm.
    for crops in (detector, tracked):
        assert crops["jdr_percent"]["Average"] > whole["jdr_percent"]["Average"] + 30.0
        assert crops["methods"]["triangulation"]["mpjpe_mm"] < 0.5 * whole["methods"]["triangulation"]["mpjpe_mm"]
        # Placed from the pixels, not the truth: the paper's ground-truth crops stay ahead.
        assert crops["jdr_percent"]["Average"] < truth["jdr_percent"]["Average"] + 5.0


@litert
def test_detector_crops_follow_the_pixels(bag):
    """Blank images: the detector finds nobody, the crops fall back to whole images and the 2D stage collapses."""
    options = EvalOptions(methods=("triangulation",), source="network")
    with BagReader(bag) as reader:
        frames, rig = list(reader.frames()), reader.rig
    stage, _ = build_evaluation_stage("network", (64, 64), 2.0, crop="detector")
    seen = summary(evaluate(frames, rig, options, LimbPriors.default(), stage=stage), "generic", options)
    for frame in frames:
        frame.images = tuple(np.zeros_like(im) for im in frame.images)
    stage, _ = build_evaluation_stage("network", (64, 64), 2.0, crop="detector")
    blind = summary(evaluate(frames, rig, options, LimbPriors.default(), stage=stage), "generic", options)
    assert stage.boxes.detected == 0 and stage.boxes.missed == FRAMES * len(rig)
    assert blind["jdr_percent"]["Average"] < seen["jdr_percent"]["Average"] - 40.0


@litert
def test_tracked_crops_detect_once_then_follow_the_pose(bag):
    stage, _ = build_evaluation_stage("network", (64, 64), 2.0, crop="tracked")
    with BagReader(bag) as reader:
        frames, rig = list(reader.frames()), reader.rig
    grids = [stage.grid_camera(c) for c in rig]
    for frame in frames:
        maps = stage(grids, frame.images, None, frame.stamp_ns)  # no ground truth handed in at all
        assert maps.shape == (4, 17, 64, 64) and np.isfinite(maps).all()
        truth_centres, truth_sides = person_boxes(np.stack([c.project(frame.joints_3d) for c in rig]))
        centres, sides = stage.boxes_used
        # Each view's crop holds the person: centre within a fifth of its box, side within 0.7-1.5x.
        assert np.all(np.linalg.norm(centres - truth_centres, axis=-1) < 0.2 * truth_sides)
        assert np.all((sides > 0.7 * truth_sides) & (sides < 1.5 * truth_sides))
    assert stage.boxes.detected == 1 and stage.boxes.tracked == FRAMES - 1  # redetect_every 10


def test_occluded_jdr_counts_only_joints_hidden_in_that_view(bag, capsys):
    truth = _eval(bag, capsys)
    keypoints = _eval(bag, capsys, "--source", "keypoints")
    views = truth["jdr_joint_views"]
    assert views["occluded"] > 0 and views["visible"] + views["occluded"] <= FRAMES * 4 * 17
    assert keypoints["jdr_joint_views"] == views
    # Rendered at every projection, occluded or not: all found. At the bag's keypoints with amplitude =
    # visibility, an occluded joint's map is empty: none of them is found, while the visible ones all are.
    assert truth["jdr_percent_occluded"]["Average"] == 100.0 == truth["jdr_percent"]["Average"]
    assert keypoints["jdr_percent"]["Average"] == 100.0
    found = [v for v in keypoints["jdr_percent_occluded"].values() if v is not None]
    assert found and max(found) < 50.0


def test_fusion_options_are_recorded_and_checked(bag, capsys):
    runs = {f: _eval(bag, capsys, "--source", "network", "--fusion", f) for f in ("none", "sum", "max")}
    for fusion, s in runs.items():
        assert s["options"]["fusion"] == fusion and s["options"]["crop"] == "ground_truth"
        assert 40.0 < s["jdr_percent"]["Average"] <= 100.0
    assert runs["none"]["jdr_percent"] != runs["sum"]["jdr_percent"]  # the fusion ran on the crop heatmaps
    for options, named in ((["--fusion", "sum"], "--fusion"), (["--source", "blazepose", "--fusion", "learned"],
                                                                "--fusion"),
                           (["--source", "keypoints", "--box-step", "1"], "--box-step")):
        assert main(["eval", "--dataset", "h36m", str(bag), "--quiet", *options]) == 2
        err = capsys.readouterr().err
        assert named in err and "error" in err, (options, err)


def test_graph_source_parameters_are_checked():
    with pytest.raises(MvposeError, match="parameter 'crop' must be one of"):
        SetHeatmapSource("network", (64, 64), 2.0, checkpoint=str(SHIPPED_CHECKPOINT), crop="magic")
    with pytest.raises(MvposeError, match="parameter 'network_fusion' must be one of"):
        SetHeatmapSource("network", (64, 64), 2.0, checkpoint=str(SHIPPED_CHECKPOINT), fusion="mean")
    with pytest.raises(MvposeError, match="apply to source 'network' only"):
        SetHeatmapSource("ground_truth", (64, 64), 2.0, crop="detector")
    with pytest.raises(MvposeError, match="must be equal for crop 'tracked'"):
        SetHeatmapSource("network", (64, 64), 2.0, checkpoint=str(SHIPPED_CHECKPOINT), input_size=(128, 96),
                         crop="tracked")


def _crop_grids(frames: range, box_step: float) -> list:
    rig, motion, spec = load_shipped_rig("h36m_S9"), load_motion(), CropSpec(128, 32)
    out = []
    for f in frames:
        uv = np.stack([c.project(motion.joints[f]) for c in rig])
        centres, sides = snap_boxes(*person_boxes(uv), 32, box_step)
        out.append([c.with_affine(A, 32, 32) for c, A in zip(rig, spec.affines(centres, sides)[1])])
    return out


def test_snapped_boxes_stay_close_and_repeat():
    rng = np.random.default_rng(0)
    centres, sides = rng.uniform(100, 900, (50, 2)), rng.uniform(100, 600, 50)
    snapped_c, snapped_s = snap_boxes(centres, sides, 32, 1.0)
    assert np.all(np.abs(np.log2(snapped_s / sides)) <= 0.5 / 16 + 1e-12)
    assert np.all(np.abs(snapped_c - centres) <= 0.5 * snapped_s[:, None] / 32 + 1e-9)
    again = snap_boxes(snapped_c + 0.01, snapped_s * 1.001, 32, 1.0)
    np.testing.assert_allclose(again[0], snapped_c)
    np.testing.assert_allclose(again[1], snapped_s)
    np.testing.assert_array_equal(snap_boxes(centres, sides, 32, 0.0)[0], centres)


@pytest.mark.parametrize("kind", ["band", "sum", "max"])
def test_cached_operators_give_what_a_fresh_layer_gives(kind):
    """Pairs whose crops repeat come from the cache; every set's output equals a layer built for it alone."""
    loaded = load_checkpoint(SHIPPED_CHECKPOINT).fusion.eval() if kind == "band" else None

    def layer():  # a layer that has seen no cameras: a copy of the checkpoint's, read once (1-5 s a read)
        if kind == "band":
            return copy.deepcopy(loaded)
        return EpipolarFusion(4, (32, 32), reduce=kind)

    sets = _crop_grids(range(0, 24, 2), 1.0)
    x = torch.rand(1, 4, 17, 32, 32)
    cached = layer()
    with torch.no_grad():
        for cams in sets:
            cached.set_cameras(cams)
            fresh = layer()
            fresh.set_cameras(cams)
            torch.testing.assert_close(cached(x), fresh(x), rtol=1e-6, atol=1e-7)
    assert cached.operator_cache.hits > 0  # a view whose snapped crop did not move keeps its pairs
    assert fresh.operator_cache.hits == 0


@litert
def test_fusion_nodes_stage_crops_the_person_from_its_image_messages(bag):
    """fusion_node's HeatmapStage with ``crop: detector``: the set's Image messages in, peaks on the person."""
    pytest.importorskip("rclpy", reason="rclpy is not installed")
    from mvpose_ros.core.evaluation.metrics import head_size_from_joints, jdr
    from mvpose_ros.core.heatmaps.maps import argmax_subpixel
    from mvpose_ros.ros.convert import array_to_image
    from mvpose_ros.ros.graph_params import FUSION_PARAMS
    from mvpose_ros.ros.heatmap_stage import HeatmapStage

    defaults = {spec.name: spec.default for spec in FUSION_PARAMS}
    with BagReader(bag) as reader:
        frames, rig = list(reader.frames()), reader.rig
    rates = {}
    for crop in ("whole", "detector"):
        stage = HeatmapStage(defaults | {"source": "network", "checkpoint": str(SHIPPED_CHECKPOINT), "crop": crop,
                                         "input_width": 128, "input_height": 128})
        grids = [stage.grid_view(cam)[0] for cam in rig]
        peaks, truth = [], []
        for frame in frames[:4]:
            msgs = [(array_to_image(im, "rgb8"), f"/cam_{k}/sync/image_raw") for k, im in enumerate(frame.images)]
            maps = stage(grids, msgs, None, frame.stamp_ns)
            peaks.append(argmax_subpixel(maps)[0])
            truth.append(np.stack([g.project(frame.joints_3d) for g in grids]))
        truth = np.stack(truth)
        rates[crop] = float(np.nanmean(jdr(np.stack(peaks), truth, head_size_from_joints(truth))))
        assert stage.seconds["source"] > 0
    assert rates["detector"] > rates["whole"] + 0.3, rates
