"""Training the multi-view pose network (``mvpose train``): config, data, the loop, checkpoints, resume, DDP.

Defaults are the paper's recipe (Qiu et al. 2019, after SimpleBaselines): Adam, lr 1e-3, 30 epochs,
lr x 0.1 at epochs 20 and 25, L2 heatmap loss with target weights on every view before and after
fusion. Config: a YAML mapping with sections ``data``, ``model``, ``optim`` and top-level
``output_dir``, ``seed``, ``threads``, ``log_every`` (see ``DEFAULTS``; unknown keys are errors
naming the key). Fusion kinds (``model.fusion.kind``): ``none`` (single view), ``dense`` / ``sparse``
(learned; ``init: geometry`` starts from the epipolar Sum operator of the mean crop cameras),
``epipolar`` (``reduce: sum | max``; nothing to learn) and ``epipolar_band`` (geometry-conditioned).
Geometric kinds are re-pointed at each group's crop cameras (``set_cameras``) every step: exact for
moving crops, but one ``set_cameras`` per group per step.

Output dir: ``last.pt`` (model, project checkpoint format), ``train_state.pt`` (optimizer, scheduler,
epoch; both ``torch.load(weights_only=True)``), ``model.pt`` at the end, ``log.jsonl`` (one JSON
record per logged step and per epoch) and ``config.yaml`` (the resolved config).

Multi-GPU: launch with ``torchrun --nproc_per_node N -m mvpose_ros.cli train --config FILE``; when
``WORLD_SIZE`` > 1 the process group is initialized (NCCL on CUDA, else gloo), data is split with a
``DistributedSampler`` and the model wrapped in ``DistributedDataParallel``; rank 0 writes the outputs.
"""

from __future__ import annotations

import copy
import json
import os
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import yaml
from torch.utils.data import DataLoader

from mvpose_ros.core.fusion.checkpoints import load_state_strict, read_checkpoint, save_checkpoint
from mvpose_ros.core.fusion.fusion_layer import CrossViewFusion, SparseCrossViewFusion
from mvpose_ros.core.fusion.geometric import CameraFusion
from mvpose_ros.core.fusion.inputs import CropSpec
from mvpose_ros.core.fusion.model import MultiViewPoseNet, build_fusion, build_model, joints_mse_loss
from mvpose_ros.errors import MvposeError
from mvpose_ros.training.dataset import MultiViewDataset

__all__ = ["DEFAULTS", "load_train_config", "validate_config", "build_dataset", "build_training_model",
           "reference_cameras", "forward_groups", "train", "TrainResult"]

#: Every key a config may set, with its default (``None``: unset).
DEFAULTS: dict = {
    "output_dir": "runs/train",
    "seed": 0,
    "threads": None,
    "log_every": 10,
    "data": {"source": "synthetic", "rig": "h36m:S9", "motions": [], "occluders": 4, "frames_per_motion": None,
             "stride": 1, "bags": [], "labels": [], "max_frames": None, "input_size": 128, "heatmap_size": 32,
             "sigma": 1.0, "margin": 1.25, "occluded_weight": 1.0, "augment": False},
    "model": {"backbone": {"depth": 50, "base_width": 64, "num_joints": 17}, "fusion": {"kind": "none"},
              "init_checkpoint": None, "freeze_backbone": False},
    "optim": {"lr": 1e-3, "epochs": 30, "lr_steps": [20, 25], "lr_factor": 0.1, "batch_size": 8,
              "weight_decay": 0.0, "max_steps_per_epoch": None, "loss_before": 1.0, "loss_after": 1.0},
}
_FUSION_CHOICES = ("none", "dense", "sparse", "epipolar", "epipolar_band")
_STATE_FILE, _LAST, _FINAL, _LOG = "train_state.pt", "last.pt", "model.pt", "log.jsonl"


def _merge(defaults: Mapping, given: Mapping, where: str) -> dict:
    out = copy.deepcopy(dict(defaults))
    for key, value in given.items():
        name = f"{where}.{key}" if where else str(key)
        if key not in defaults:
            raise MvposeError(f"train config: unknown key '{name}' (known: {sorted(defaults)})")
        if isinstance(defaults[key], Mapping) and key != "backbone" and key != "fusion":
            if not isinstance(value, Mapping):
                raise MvposeError(f"train config: '{name}' must be a mapping")
            out[key] = _merge(defaults[key], value, name)
        else:
            out[key] = value
    return out


def _check(cond: bool, key: str, what: str, value: object) -> None:
    if not cond:
        raise MvposeError(f"train config: '{key}' {what}, got {value!r}")


def validate_config(given: Mapping | None, source: str = "train config") -> dict:
    """Defaults filled in and every value checked; MvposeError names the bad key."""
    if given is not None and not isinstance(given, Mapping):
        raise MvposeError(f"{source}: top level must be a mapping")
    cfg = _merge(DEFAULTS, given or {}, "")
    d, m, o = cfg["data"], cfg["model"], cfg["optim"]
    _check(d["source"] in ("synthetic", "bag"), "data.source", "must be 'synthetic' or 'bag'", d["source"])
    for key in ("motions", "bags", "labels", "lr_steps"):
        sec = o if key == "lr_steps" else d
        _check(isinstance(sec[key], list), f"{'optim' if sec is o else 'data'}.{key}", "must be a list", sec[key])
    if d["source"] == "synthetic":
        _check(bool(d["motions"]), "data.motions", "needs at least one motion file for source 'synthetic'", [])
    else:
        _check(bool(d["bags"]), "data.bags", "needs at least one bag for source 'bag'", [])
        _check(len(d["labels"]) in (0, len(d["bags"])), "data.labels", "must be empty or one per bag", d["labels"])
    for sec, name, key in ((d, "data", "input_size"), (d, "data", "heatmap_size"), (o, "optim", "epochs"),
                           (o, "optim", "batch_size"), (cfg, "", "log_every"), (d, "data", "stride")):
        _check(isinstance(sec[key], int) and sec[key] >= 1, f"{name}.{key}".lstrip("."), "must be an integer >= 1",
               sec[key])
    for key in ("lr", "lr_factor", "loss_before", "loss_after", "weight_decay"):
        _check(isinstance(o[key], (int, float)) and o[key] >= 0, f"optim.{key}", "must be a number >= 0", o[key])
    _check(isinstance(m["backbone"], Mapping), "model.backbone", "must be a mapping", m["backbone"])
    fusion = m["fusion"] if m["fusion"] is not None else {"kind": "none"}
    _check(isinstance(fusion, Mapping) and fusion.get("kind") in _FUSION_CHOICES, "model.fusion.kind",
           f"must be one of {list(_FUSION_CHOICES)}", fusion.get("kind") if isinstance(fusion, Mapping) else fusion)
    m["fusion"] = dict(fusion)
    CropSpec(d["input_size"], d["heatmap_size"], float(d["sigma"]), float(d["margin"]))
    return cfg


def load_train_config(path: str | Path) -> dict:
    """Read and validate a training YAML (``yaml.safe_load``)."""
    path = Path(path)
    if not path.is_file():
        raise MvposeError(f"train config '{path}' not found")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError, OSError) as exc:
        raise MvposeError(f"train config '{path}' is not valid YAML ({exc})") from exc
    try:
        return validate_config(data, f"train config '{path}'")
    except MvposeError:
        raise
    except (TypeError, ValueError, OverflowError, KeyError, IndexError, AttributeError) as exc:  # a mistyped field
        raise MvposeError(f"train config '{path}': a field has the wrong type ({type(exc).__name__}: {exc})") from exc


def build_dataset(data_cfg: Mapping, seed: int = 0) -> MultiViewDataset:
    """The training groups of a validated ``data`` section."""
    spec = CropSpec(data_cfg["input_size"], data_cfg["heatmap_size"], float(data_cfg["sigma"]),
                    float(data_cfg["margin"]))
    if data_cfg["source"] == "bag":
        labels = data_cfg["labels"] or [None] * len(data_cfg["bags"])
        parts = [MultiViewDataset.from_bag(b, spec, lab, data_cfg["max_frames"], augment=data_cfg["augment"],
                                           seed=seed) for b, lab in zip(data_cfg["bags"], labels)]
        return parts[0] if len(parts) == 1 else MultiViewDataset.concat(parts)
    from mvpose_ros.io.synthetic import SyntheticScene, load_motion, place_occluders, resolve_rig

    rig = resolve_rig(data_cfg["rig"])
    parts = []
    for k, path in enumerate(data_cfg["motions"]):
        motion = load_motion(path)
        scene = SyntheticScene(rig, motion, place_occluders(int(data_cfg["occluders"]), motion, rig, seed + k))
        indices = scene.frame_indices(data_cfg["frames_per_motion"], data_cfg["stride"])
        parts.append(MultiViewDataset.from_scene(scene, indices, spec, float(data_cfg["occluded_weight"]),
                                                 augment=data_cfg["augment"], seed=seed))
    return parts[0] if len(parts) == 1 else MultiViewDataset.concat(parts)


def reference_cameras(dataset: MultiViewDataset, index: int = 0) -> list:
    """Heatmap-grid cameras of rig ``index`` through each view's mean crop (for rig-bound learned fusion)."""
    s = dataset.spec.heatmap_size
    mean = dataset.heatmap_affines.mean(axis=0)
    return [cam.with_affine(A, s, s) for cam, A in zip(dataset.rigs[index], mean)]


def build_training_model(model_cfg: Mapping, dataset: MultiViewDataset) -> MultiViewPoseNet:
    """Backbone (+ optional ``init_checkpoint`` backbone weights) and the configured fusion layer."""
    backbone = {"num_joints": dataset.num_joints, **dict(model_cfg["backbone"])}
    model = build_model({"backbone": backbone, "fusion": None}, source="train config 'model.backbone'")
    if model_cfg["init_checkpoint"]:
        payload = read_checkpoint(model_cfg["init_checkpoint"])
        state = {k[len("backbone."):]: v for k, v in payload["state_dict"].items() if k.startswith("backbone.")}
        load_state_strict(model.backbone, state, f"checkpoint '{model_cfg['init_checkpoint']}' (backbone)")
    fusion = dict(model_cfg["fusion"])
    kind = fusion.pop("kind")
    views, size = dataset.num_views, [dataset.spec.heatmap_size] * 2
    where = "train config 'model.fusion'"
    try:
        if kind in ("dense", "sparse") and fusion.pop("init", "zeros") == "geometry":
            cams = reference_cameras(dataset)
            model.fusion = (CrossViewFusion.from_geometry(cams, **fusion) if kind == "dense"
                            else SparseCrossViewFusion.from_geometry(cams, **fusion))
        elif kind == "sparse":
            model.fusion = SparseCrossViewFusion.from_geometry(reference_cameras(dataset), init="zeros", **fusion)
        elif kind != "none":
            model.fusion = build_fusion({"kind": kind, "num_views": views, "heatmap_size": size, **fusion},
                                        source=where)
    except TypeError as exc:
        raise MvposeError(f"{where}: bad fields for kind '{kind}' ({exc})") from exc
    if model_cfg["freeze_backbone"]:
        model.backbone.requires_grad_(False)
    return model


def forward_groups(model: torch.nn.Module, images: torch.Tensor, indices: torch.Tensor,
                   dataset: MultiViewDataset) -> tuple[torch.Tensor, torch.Tensor]:
    """(before, after) (B, V, J, h, w); a geometric fusion is re-pointed at each group's crop cameras."""
    net = model.module if hasattr(model, "module") else model
    if not isinstance(net.fusion, CameraFusion):
        return model(images)
    heatmaps = net.backbone(images.flatten(0, 1))
    before = heatmaps.reshape(*images.shape[:2], *heatmaps.shape[1:])
    after = []
    for b, index in enumerate(indices.tolist()):
        net.fusion.set_cameras(dataset.heatmap_cameras(index))
        after.append(net.fusion(before[b:b + 1]))
    return before, torch.cat(after)


def _all_reduce_grads(params: list[torch.nn.Parameter], world: int) -> None:
    """Average gradients over ranks (the geometric-fusion path calls the backbone outside DDP)."""
    for p in params:
        if p.grad is not None:
            torch.distributed.all_reduce(p.grad)
            p.grad /= world


@dataclass
class TrainResult:
    """What ``train`` did: output dir, epochs run, steps, last epoch mean loss, wall seconds."""

    output_dir: Path
    epochs: int
    steps: int
    final_loss: float
    seconds: float


def _log(path: Path, record: Mapping) -> None:
    with path.open("a") as fh:
        fh.write(json.dumps(dict(record)) + "\n")


def _distributed() -> tuple[int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not torch.distributed.is_initialized():
        backend = "nccl" if torch.cuda.is_available() else "gloo"
        torch.distributed.init_process_group(backend)
    return (torch.distributed.get_rank(), world) if world > 1 else (0, 1)


def train(cfg: Mapping, resume: bool = False, dataset: MultiViewDataset | None = None,
          progress: bool = True) -> TrainResult:
    """Train with a validated config (``validate_config``); ``resume`` continues from the output dir."""
    start_time = time.perf_counter()
    rank, world = _distributed()
    if cfg["threads"]:
        torch.set_num_threads(int(cfg["threads"]))
    torch.manual_seed(cfg["seed"])
    np.random.seed(cfg["seed"])
    out = Path(cfg["output_dir"])
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.yaml").write_text(yaml.safe_dump(json.loads(json.dumps(cfg)), sort_keys=False))
    dataset = dataset if dataset is not None else build_dataset(cfg["data"], cfg["seed"])
    device = torch.device(f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}" if torch.cuda.is_available() else "cpu")
    model = build_training_model(cfg["model"], dataset)
    o = cfg["optim"]
    params = [p for p in model.parameters() if p.requires_grad]
    if not params:
        raise MvposeError("train config: nothing to train (frozen backbone and a fusion without parameters)")
    optimizer = torch.optim.Adam(params, lr=float(o["lr"]), weight_decay=float(o["weight_decay"]))
    scheduler = torch.optim.lr_scheduler.MultiStepLR(optimizer, [int(e) for e in o["lr_steps"]], float(o["lr_factor"]))
    first_epoch, step = 0, 0
    if resume and (out / _STATE_FILE).is_file():
        payload = read_checkpoint(out / _LAST)
        load_state_strict(model, payload["state_dict"], f"checkpoint '{out / _LAST}'")
        state = torch.load(out / _STATE_FILE, map_location="cpu", weights_only=True)
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        first_epoch, step = int(state["epoch"]), int(state["step"])
    model.to(device)
    net = model
    manual_sync = world > 1 and isinstance(net.fusion, CameraFusion)
    if world > 1 and not manual_sync:
        model = torch.nn.parallel.DistributedDataParallel(model, find_unused_parameters=True)
    sampler = (torch.utils.data.distributed.DistributedSampler(dataset, world, rank, seed=cfg["seed"])
               if world > 1 else None)
    generator = torch.Generator().manual_seed(cfg["seed"])
    loader = DataLoader(dataset, batch_size=o["batch_size"], shuffle=sampler is None, sampler=sampler,
                        generator=generator, drop_last=len(dataset) >= o["batch_size"])
    mean_loss = float("nan")
    for epoch in range(first_epoch, o["epochs"]):
        if sampler is not None:
            sampler.set_epoch(epoch)
        model.train()
        if cfg["model"]["freeze_backbone"]:
            net.backbone.eval()  # frozen BatchNorm statistics too
        losses, tick = [], time.perf_counter()
        for it, batch in enumerate(loader):
            if o["max_steps_per_epoch"] and it >= o["max_steps_per_epoch"]:
                break
            images, target = batch["images"].to(device), batch["target"].to(device)
            weight = batch["target_weight"].to(device)
            before, after = forward_groups(model, images, batch["index"], dataset)
            lb, la = joints_mse_loss(before, target, weight), joints_mse_loss(after, target, weight)
            loss = o["loss_before"] * lb + o["loss_after"] * la
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if manual_sync:
                _all_reduce_grads(params, world)
            optimizer.step()
            step += 1
            losses.append(float(loss.detach()))
            if rank == 0 and step % cfg["log_every"] == 0:
                record = {"epoch": epoch, "step": step, "loss": losses[-1], "loss_before": float(lb.detach()),
                          "loss_after": float(la.detach()), "lr": optimizer.param_groups[0]["lr"],
                          "time_s": round(time.perf_counter() - start_time, 2)}
                _log(out / _LOG, record)
                if progress:
                    print(f"epoch {epoch + 1}/{o['epochs']} step {step} loss {losses[-1]:.3e} "
                          f"(before {record['loss_before']:.3e}, after {record['loss_after']:.3e}) "
                          f"lr {record['lr']:.1e} "
                          f"{(time.perf_counter() - tick) / (it + 1):.2f} s/it", file=sys.stderr)
        scheduler.step()
        mean_loss = float(np.mean(losses)) if losses else float("nan")
        if rank == 0:
            _log(out / _LOG, {"epoch": epoch, "step": step, "epoch_loss": mean_loss,
                              "time_s": round(time.perf_counter() - start_time, 2)})
            save_checkpoint(out / _LAST, net, {"epoch": epoch + 1, "step": step})
            torch.save({"epoch": epoch + 1, "step": step, "optimizer": optimizer.state_dict(),
                        "scheduler": scheduler.state_dict()}, out / _STATE_FILE)
    if rank == 0:
        save_checkpoint(out / _FINAL, net, {"epochs": o["epochs"], "step": step, "final_loss": mean_loss})
    if world > 1:
        torch.distributed.barrier()
    return TrainResult(out, o["epochs"] - first_epoch, step, mean_loss, time.perf_counter() - start_time)
