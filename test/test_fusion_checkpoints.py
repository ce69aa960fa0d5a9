"""Checkpoints: project format round trip, weights_only loading, clear errors, import of official weights."""

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from mvpose_ros.cli import main
from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.fusion.checkpoints import (
    import_official,
    load_checkpoint,
    load_state_strict,
    read_checkpoint,
    save_checkpoint,
)
from mvpose_ros.core.fusion.fusion_layer import SparseCrossViewFusion
from mvpose_ros.core.fusion.model import MultiViewPoseNet, build_model
from mvpose_ros.errors import MvposeError

REPO = Path(__file__).resolve().parents[1]
TINY = {"depth": 18, "num_joints": 5, "base_width": 8, "deconv_filters": 16}
BN = ("weight", "bias", "running_mean", "running_var", "num_batches_tracked")


def _bn(name, channels):
    return {f"{name}.{p}": () if p == "num_batches_tracked" else (channels,) for p in BN}


def official_shapes(depth=50, width=64, joints=20, side=16, views=4, deconv=256):
    """Names and shapes of an official multiview pose_resnet state_dict, written from the paper's architecture."""
    kind, counts = {18: ("basic", (2, 2, 2, 2)), 50: ("bottleneck", (3, 4, 6, 3))}[depth]
    expansion = 4 if kind == "bottleneck" else 1
    shapes = {"conv1.weight": (width, 3, 7, 7), **_bn("bn1", width)}
    inplanes = width
    for stage, count in enumerate(counts, start=1):
        planes = width * 2 ** (stage - 1)
        for b in range(count):
            pre = f"layer{stage}.{b}"
            if kind == "bottleneck":
                convs = [(planes, inplanes, 1), (planes, planes, 3), (planes * 4, planes, 1)]
            else:
                convs = [(planes, inplanes, 3), (planes, planes, 3)]
            for c, (out, inp, k) in enumerate(convs, start=1):
                shapes[f"{pre}.conv{c}.weight"] = (out, inp, k, k)
                shapes.update(_bn(f"{pre}.bn{c}", out))
            if b == 0 and inplanes != planes * expansion:
                shapes[f"{pre}.downsample.0.weight"] = (planes * expansion, inplanes, 1, 1)
                shapes.update(_bn(f"{pre}.downsample.1", planes * expansion))
            inplanes = planes * expansion
    for i in range(3):
        shapes[f"deconv_layers.{3 * i}.weight"] = (inplanes, deconv, 4, 4)
        shapes.update(_bn(f"deconv_layers.{3 * i + 1}", deconv))
        inplanes = deconv
    shapes.update({"final_layer.weight": (joints, deconv, 1, 1), "final_layer.bias": (joints,)})
    state = {f"resnet.{k}": v for k, v in shapes.items()}
    for k in range(views * (views - 1)):
        state[f"aggre_layer.aggre.{k}.weight"] = (side * side, side * side)
    return state


def official_state(seed=0, **kwargs):
    g = torch.Generator().manual_seed(seed)
    out = {}
    for name, shape in official_shapes(**kwargs).items():
        if name.endswith("num_batches_tracked"):
            out[name] = torch.tensor(1000)
        elif name.endswith("running_var"):
            out[name] = torch.rand(shape, generator=g) + 0.5
        else:
            out[name] = torch.randn(shape, generator=g) * 0.05
    return out


def test_our_backbone_has_the_official_names_and_shapes():
    ours = build_model({"backbone": {"depth": 50, "num_joints": 20}, "fusion": None}).state_dict()
    official = {k[len("resnet."):]: v for k, v in official_shapes().items() if k.startswith("resnet.")}
    assert {k[len("backbone."):]: tuple(v.shape) for k, v in ours.items()} == official


def test_import_official_resnet50_and_fuse_like_the_official_layer(tmp_path):
    state = official_state()
    src = tmp_path / "checkpoint.pth.tar"
    torch.save({"epoch": 30, "model": "multiview_pose_resnet", "perf": 0.91,
                "state_dict": {f"module.{k}": v for k, v in state.items()}}, src)
    config, converted, info = import_official(src)
    assert info["backbone_tensors"] == sum(k.startswith("resnet.") for k in state)
    assert (info["fusion_pairs"], info["num_joints"], info["depth"], info["heatmap_size"]) == (12, 20, 50, [16, 16])
    assert config["fusion"]["heatmap_size"] == [16, 16]
    model = build_model(config)
    load_state_strict(model, converted, str(src))
    for name, value in model.backbone.state_dict().items():
        assert torch.equal(value, state[f"resnet.{name}"]), name
    x = torch.rand(2, 4, 3, 16, 16)
    fused = model.fusion(x)
    for i in range(4):  # the official rule: 0.4 own + 0.2 * (other_flat @ W_k), k counting per target
        expected = 0.4 * x[:, i].reshape(6, 256)
        others = [j for j in range(4) if j != i]
        for slot, j in enumerate(others):
            expected = expected + 0.2 * x[:, j].reshape(6, 256) @ state[f"aggre_layer.aggre.{3 * i + slot}.weight"]
        assert torch.allclose(fused[:, i].reshape(6, 256), expected, atol=1e-4)
    with torch.no_grad():
        before, after = model.eval()(torch.rand(1, 4, 3, 64, 64))
    assert after.shape == (1, 4, 20, 16, 16)


def test_import_bare_state_dict_and_errors():
    state = official_state(depth=18, width=8, joints=7, side=4, views=3, deconv=16)
    config, converted, info = import_official(state, num_views=3, fusion_dtype="float16")
    assert (info["depth"], info["fusion_pairs"], config["backbone"]["base_width"]) == (18, 6, 8)
    assert converted["fusion.weight"].dtype == torch.float16
    load_state_strict(build_model(config), converted, "bare")
    with pytest.raises(MvposeError, match="fits 3 views"):
        import_official(state, num_views=4)
    no_counters = {k: v for k, v in state.items() if not k.endswith("num_batches_tracked")}
    assert import_official(no_counters, num_views=3)[2]["filled"] > 0
    with pytest.raises(MvposeError, match="neither backbone nor fusion"):
        import_official({**state, "extra.head.weight": torch.zeros(1)}, num_views=3)
    backbone_only = {k[len("resnet."):]: v for k, v in state.items() if k.startswith("resnet.")}
    config, _, info = import_official(backbone_only)
    assert config["fusion"] is None and info["fusion_pairs"] == 0


def test_round_trip_dense_sparse_and_geometric(tmp_path):
    torch.manual_seed(0)
    cams = [c.scaled(8 / c.width, 8 / c.height) for c in load_shipped_rig("h36m_S11")]
    dense = build_model({"backbone": TINY, "fusion": {"kind": "dense", "num_views": 4, "heatmap_size": [8, 8],
                                                      "combination": "learned", "init": "normal"}})
    sparse = MultiViewPoseNet(dense.backbone, SparseCrossViewFusion.from_geometry(cams, band_px=1.0))
    band = build_model({"backbone": TINY, "fusion": {"kind": "epipolar_band", "num_views": 4,
                                                     "heatmap_size": [8, 8], "profile_bins": 3}}, cameras=cams)
    with torch.no_grad():
        band.fusion.profile.add_(0.1)
    x = torch.rand(1, 4, 3, 32, 32)
    for name, model in [("dense", dense), ("sparse", sparse), ("band", band)]:
        path = tmp_path / f"{name}.pt"
        save_checkpoint(path, model.eval(), meta={"note": name})
        assert read_checkpoint(path)["meta"] == {"note": name}
        loaded = load_checkpoint(path, cameras=cams)
        with torch.no_grad():
            assert torch.equal(loaded(x)[1], model(x)[1]), name


def test_loading_is_weights_only_and_errors_name_the_file(tmp_path):
    model = build_model({"backbone": TINY, "fusion": None})
    evil = tmp_path / "evil.pt"
    torch.save({"format_version": 1, "config": model.config(), "state_dict": model.state_dict(),
                "meta": argparse.Namespace(run="rm -rf")}, evil)
    with pytest.raises(MvposeError, match="evil.pt.*weights_only"):
        load_checkpoint(evil)
    good = tmp_path / "good.pt"
    save_checkpoint(good, model)
    payload = torch.load(good, weights_only=True)
    del payload["state_dict"]["backbone.final_layer.bias"]
    torch.save(payload, tmp_path / "missing.pt")
    with pytest.raises(MvposeError, match=r"missing.pt.*1 missing keys \(backbone.final_layer.bias\)"):
        load_checkpoint(tmp_path / "missing.pt")
    payload = torch.load(good, weights_only=True)
    payload["config"]["backbone"]["num_joints"] = 6
    torch.save(payload, tmp_path / "shape.pt")
    with pytest.raises(MvposeError, match=r"shape.pt.*final_layer.weight: file \(5, 16, 1, 1\) vs model \(6, 16"):
        load_checkpoint(tmp_path / "shape.pt")
    payload["format_version"] = 99
    torch.save(payload, tmp_path / "future.pt")
    with pytest.raises(MvposeError, match="future.pt.*format_version"):
        load_checkpoint(tmp_path / "future.pt")
    torch.save(model.state_dict(), tmp_path / "bare.pt")
    with pytest.raises(MvposeError, match="import-checkpoint"):
        load_checkpoint(tmp_path / "bare.pt")
    with pytest.raises(MvposeError, match="nothere.pt.*not found"):
        load_checkpoint(tmp_path / "nothere.pt")


def test_cli_import_checkpoint(tmp_path, capsys):
    src, dst = tmp_path / "official.pth", tmp_path / "mvpose.pt"
    shape = {"depth": 18, "width": 8, "joints": 20, "side": 8, "deconv": 16}
    torch.save(official_state(**shape), src)
    assert main(["import-checkpoint", str(src), str(dst)]) == 0
    line = json.loads(capsys.readouterr().out.strip())
    backbone_tensors = sum(k.startswith("resnet.") for k in official_shapes(**shape))
    assert (line["fusion_pairs"], line["num_joints"], line["backbone_tensors"]) == (12, 20, backbone_tensors)
    model = load_checkpoint(dst)
    assert model.fusion.weight.shape == (12, 64, 64)
    assert main(["import-checkpoint", str(src), str(dst), "--num-views", "3"]) == 2
    assert "fits 4 views" in capsys.readouterr().err
    result = subprocess.run([sys.executable, "-m", "mvpose_ros.cli", "import-checkpoint", str(src),
                             str(tmp_path / "b.pt"), "--fusion-dtype", "bfloat16"],
                            capture_output=True, text=True, cwd=REPO)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["heatmap_size"] == [8, 8]
    assert load_checkpoint(tmp_path / "b.pt").fusion.weight.dtype == torch.bfloat16
