"""`mvpose eval` / `mvpose demo` with a real 2D stage on the bag's images: the shipped fusion model, BlazePose."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from mvpose_ros.cli import main
from mvpose_ros.core.evaluation.methods import EvalOptions, evaluate, summary
from mvpose_ros.core.pose3d.limb_priors import LimbPriors
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.bag_reader import BagReader
from mvpose_ros.stages.evaluation_stage import SHIPPED_CHECKPOINT, build_evaluation_stage, checkpoint_input_size

FRAMES = 4


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> dict[str, Path]:
    """The same 4-frame synthetic scene (H36M S9 cameras at 0.2: 200 px images) as JPEG and as raw images."""
    root = tmp_path_factory.mktemp("image_sources")
    out = {}
    for kind, extra in (("jpeg", []), ("raw", ["--raw-images"])):
        out[kind] = root / kind
        assert main(["convert", "synthetic", "--frames", str(FRAMES), "--stride", "25", "--scale", "0.2",
                     "--out", str(out[kind]), "--quiet", *extra]) == 0
    return out


def _eval(bag: Path, capsys, *options: str) -> dict:
    assert main(["eval", "--dataset", "h36m", str(bag), "--json", "--quiet", *options]) == 0
    return json.loads(capsys.readouterr().out)


def test_network_source_reads_both_image_topics_and_reports_jdr_and_mpjpe(bags, capsys):
    with BagReader(bags["jpeg"]) as reader:
        assert reader.image_topics[0].endswith("/compressed")
    with BagReader(bags["raw"]) as reader:
        assert reader.image_topics[0] == "/cam_0/image_raw"
    jpeg, raw = (_eval(bags[k], capsys, "--source", "network") for k in ("jpeg", "raw"))
    for s in (jpeg, raw):
        assert s["frames"] == FRAMES and s["options"]["source"] == "network"
        assert s["options"]["checkpoint"] == str(SHIPPED_CHECKPOINT) and s["options"]["crop"] == "ground_truth"
        assert s["options"]["input_size"] == [128, 128]
        assert set(s["methods"]) == {"triangulation", "psm", "rpsm"}
        # A small real model, not the ground truth: good 2D, but far from exact.
        assert 60.0 < s["jdr_percent"]["Average"] < 100.0
        for value in s["methods"].values():
            assert 10.0 < value["mpjpe_mm"] < 250.0
    # JPEG at quality 90 changes the pixels a little, not the figures much.
    assert abs(jpeg["jdr_percent"]["Average"] - raw["jdr_percent"]["Average"]) < 10.0
    assert abs(jpeg["methods"]["rpsm"]["mpjpe_mm"] - raw["methods"]["rpsm"]["mpjpe_mm"]) < 30.0
    truth = _eval(bags["jpeg"], capsys)
    assert truth["jdr_percent"]["Average"] == 100.0 and truth["options"]["source"] == "ground_truth"


def test_network_on_whole_images_is_what_fusion_node_does_and_is_worse(bags, capsys):
    crops = _eval(bags["jpeg"], capsys, "--source", "network", "--method", "triangulation")
    whole = _eval(bags["jpeg"], capsys, "--source", "network", "--method", "triangulation", "--crop", "whole")
    assert whole["options"]["crop"] == "whole" and whole["options"]["heatmap_size"] == [32, 32]
    # The shipped model was trained on person crops: the whole 200 px view at 128 px makes the person tiny.
    assert whole["jdr_percent"]["Average"] < crops["jdr_percent"]["Average"] - 20.0


def test_the_network_stage_sees_the_pixels(bags):
    """Blank images, same ground truth (which places the crops): the 2D stage collapses."""
    stage, _ = build_evaluation_stage("network", (64, 64), 2.0)
    options = EvalOptions(methods=("triangulation",), source="network")
    with BagReader(bags["raw"]) as reader:
        frames, rig = list(reader.frames()), reader.rig
    seen = summary(evaluate(frames, rig, options, LimbPriors.default(), stage=stage), "generic", options)
    for frame in frames:
        frame.images = tuple(np.zeros_like(im) for im in frame.images)
    blind = summary(evaluate(frames, rig, options, LimbPriors.default(), stage=stage), "generic", options)
    assert seen["jdr_percent"]["Average"] > 60.0
    assert blind["jdr_percent"]["Average"] < seen["jdr_percent"]["Average"] - 40.0


def test_checkpoint_input_size_follows_the_fusion_layer():
    assert checkpoint_input_size(SHIPPED_CHECKPOINT) == 128  # 32 px heatmaps x stride 4


def test_bad_source_options_are_named(bags, capsys, tmp_path):
    cases = [
        (["--source", "ground_truth", "--checkpoint", str(SHIPPED_CHECKPOINT)], "--checkpoint"),
        (["--source", "network", "--corruption", "realistic"], "--corruption"),
        (["--source", "network", "--checkpoint", str(tmp_path / "missing.pt")], "missing.pt"),
        (["--source", "keypoints", "--crop", "whole"], "--crop"),
    ]
    for options, named in cases:
        assert main(["eval", "--dataset", "h36m", str(bags["jpeg"]), "--quiet", *options]) == 2
        err = capsys.readouterr().err
        assert named in err and "error" in err, (options, err)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    assert main(["eval", "--dataset", "h36m", str(bags["jpeg"]), "--quiet", "--source", "network",
                 "--checkpoint", str(bad)]) == 2
    assert "bad.pt" in capsys.readouterr().err


def test_an_image_source_needs_its_stage_and_frames_need_images(bags):
    with BagReader(bags["raw"]) as reader:
        frames, rig = list(reader.frames(images=False)), reader.rig
    with pytest.raises(MvposeError, match="2D stage"):
        evaluate(frames, rig, EvalOptions(source="network"), LimbPriors.default())
    stage, _ = build_evaluation_stage("network", (64, 64), 2.0)
    with pytest.raises(MvposeError, match="0 images for 4 cameras"):
        evaluate(frames, rig, EvalOptions(source="network"), LimbPriors.default(), stage=stage)


def test_demo_runs_the_shipped_model_on_its_rendered_images(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--frames", "3", "--source", "network", "--no-graph", "--json", "--quiet",
                 "--out", str(out)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["source"] == "network" and report["corruption"] == "none"
    assert report["source_options"]["checkpoint"] == str(SHIPPED_CHECKPOINT)
    assert report["jdr_average_percent"] is not None and 60.0 < report["jdr_average_percent"] < 100.0
    assert all(10.0 < v["mpjpe_mm"] < 250.0 for v in report["methods"].values())
    assert "network on the bag's rendered images" in (out / "report.md").read_text()


@pytest.mark.skipif(importlib.util.find_spec("mediapipe") is None, reason="MediaPipe (the blazepose extra) missing")
def test_blazepose_source_on_the_rendered_images(tmp_path, capsys):
    bag = tmp_path / "bag"
    # BlazePose needs a person of some size: 0.5 of the 1000 px H36M views.
    assert main(["convert", "synthetic", "--frames", "2", "--stride", "50", "--scale", "0.5", "--out", str(bag),
                 "--quiet"]) == 0
    s = _eval(bag, capsys, "--source", "blazepose", "--method", "triangulation")
    assert s["options"]["source"] == "blazepose" and s["options"]["min_confidence"] == 0.3
    assert s["frames"] == 2
    # The rendered figure is a capsule body, not a photo: BlazePose finds most joints (75 % here), not all.
    assert 40.0 < s["jdr_percent"]["Average"] < 100.0
    assert 10.0 < s["methods"]["triangulation"]["mpjpe_mm"] < 400.0


def test_a_backbone_only_checkpoint_runs_per_view(bags, tmp_path, capsys):
    """--checkpoint with the shipped model's trained backbone and no fusion layer: per-view heatmaps."""
    from mvpose_ros.core.fusion.checkpoints import load_checkpoint, save_checkpoint
    from mvpose_ros.core.fusion.model import build_model

    shipped = load_checkpoint(SHIPPED_CHECKPOINT)
    model = build_model({"backbone": shipped.config()["backbone"], "fusion": None})
    model.backbone.load_state_dict(shipped.backbone.state_dict())
    path = tmp_path / "backbone_only.pt"
    save_checkpoint(path, model)
    assert checkpoint_input_size(path) == 256  # no fusion layer to size the input by
    s = _eval(bags["jpeg"], capsys, "--source", "network", "--checkpoint", str(path), "--input-size", "128",
              "--method", "triangulation")
    assert s["options"]["checkpoint"] == str(path) and s["options"]["input_size"] == [128, 128]
    assert 50.0 < s["jdr_percent"]["Average"] < 100.0
    assert 10.0 < s["methods"]["triangulation"]["mpjpe_mm"] < 300.0


def test_demo_graph_runs_fusion_nodes_network_source(tmp_path, capsys):
    pytest.importorskip("rclpy")
    assert main(["demo", "--frames", "2", "--source", "network", "--json", "--quiet", "--out", str(tmp_path)]) == 0
    graph = json.loads(capsys.readouterr().out)["graph"]
    assert graph["source"] == "network" and not graph["corrupted"]
    assert graph["poses_out"] == graph["frames_in"] == 2 and graph["sets_dropped"] == 0  # slow sets are waited for
    assert graph["mpjpe_mm"] is not None and graph["mpjpe_mm"] > 0
