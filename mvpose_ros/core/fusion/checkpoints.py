"""Model checkpoints: the project format, strict loading with clear errors, and import of official weights.

Project format (``torch.save`` of a dict): ``format_version`` (int), ``config`` (plain dict, see
``mvpose_ros.core.fusion.model``), ``state_dict`` (name -> tensor), optional ``meta`` (plain dict).
Loading always uses ``torch.load(weights_only=True)``: no arbitrary objects are unpickled.

Official checkpoints (Microsoft multiview-human-pose-estimation-pytorch, ResNet backbones): a bare
state_dict or a dict with ``state_dict``, keys maybe prefixed ``module.`` (DataParallel). Backbone
under ``resnet.`` with SimpleBaselines names; fusion matrices ``aggre_layer.aggre.{k}.weight``, a
plain (HW, HW) parameter per pair used as ``heatmap_flat @ W`` (source rows, target columns: the
orientation kept here), k over the other views of target 0, then of target 1, ... in index order;
heatmaps square (the official layer is sized by the heatmap width alone), usually 20 joints. Fixed
combination 0.4 own + 0.2 per other view. A plain SimpleBaselines state_dict (no ``resnet.``
prefix, no fusion) imports as a backbone-only model.
"""

from __future__ import annotations

import math
import pickle
import re
import struct
import zipfile
from collections.abc import Mapping
from pathlib import Path

import torch
from torch import nn

from mvpose_ros.core.fusion.backbone import RESNET_SPECS, BackboneConfig
from mvpose_ros.core.fusion.fusion_layer import DTYPES, view_pairs
from mvpose_ros.core.fusion.model import MultiViewPoseNet, build_model
from mvpose_ros.errors import MvposeError

__all__ = [
    "FORMAT_VERSION",
    "save_checkpoint",
    "read_checkpoint",
    "load_checkpoint",
    "load_state_strict",
    "import_official",
    "convert_official_checkpoint",
]

FORMAT_VERSION = 1
_SHOWN = 5  # names listed in error messages
_FUSION_KEY = re.compile(r"^aggre_layer\.aggre\.(\d+)\.weight$")
_OFFICIAL_WEIGHTS = (0.4, 0.2)  # own, per other view (4 views)


def save_checkpoint(path: str | Path, model: MultiViewPoseNet, meta: Mapping | None = None) -> None:
    """Write ``model`` in the project format; ``meta``: plain values only (str, numbers, lists, dicts)."""
    path = Path(path)
    if not path.parent.is_dir():
        raise MvposeError(f"checkpoint '{path}': folder '{path.parent}' does not exist")
    payload = {"format_version": FORMAT_VERSION, "config": model.config(),
               "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
               "meta": dict(meta or {})}
    torch.save(payload, path)


def _torch_load(path: Path) -> object:
    if not path.is_file():
        raise MvposeError(f"checkpoint '{path}' not found")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        raise MvposeError(
            f"checkpoint '{path}' holds objects other than tensors and plain containers; "
            f"refusing to load it (weights_only): {str(exc).splitlines()[0]}"
        ) from exc
    except (RuntimeError, OSError, EOFError, ValueError, KeyError, IndexError, TypeError, AttributeError,
            struct.error, OverflowError, MemoryError, zipfile.BadZipFile) as exc:  # legacy pickle parser on junk
        raise MvposeError(f"checkpoint '{path}' is not a readable torch file ({type(exc).__name__}: {exc})") from exc


def read_checkpoint(path: str | Path) -> dict:
    """The validated payload of a project checkpoint (see the module docstring)."""
    path = Path(path)
    payload = _torch_load(path)
    if not isinstance(payload, dict) or "format_version" not in payload:
        raise MvposeError(f"checkpoint '{path}' is not in the mvpose format (no 'format_version'); "
                          f"official checkpoints need 'mvpose import-checkpoint' first")
    version = payload["format_version"]
    if not isinstance(version, int) or version > FORMAT_VERSION or version < 1:
        raise MvposeError(f"checkpoint '{path}': field 'format_version' {version!r} is not supported "
                          f"(this mvpose reads 1..{FORMAT_VERSION})")
    if not isinstance(payload.get("config"), dict):
        raise MvposeError(f"checkpoint '{path}': field 'config' must be a dict")
    state = payload.get("state_dict")
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise MvposeError(f"checkpoint '{path}': field 'state_dict' must map names to tensors")
    return payload


def load_state_strict(model: nn.Module, state_dict: Mapping[str, torch.Tensor], source: str) -> None:
    """Load with every key and shape checked; MvposeError naming ``source`` lists what does not fit."""
    _raise_if_unfit(model.state_dict(), state_dict, source)
    model.load_state_dict(state_dict, strict=True)


def _raise_if_unfit(expected: Mapping[str, torch.Tensor], state_dict: Mapping[str, torch.Tensor], source: str) -> None:
    missing = [k for k in expected if k not in state_dict]
    unexpected = [k for k in state_dict if k not in expected]
    mismatched = [f"{k}: file {tuple(state_dict[k].shape)} vs model {tuple(v.shape)}"
                  for k, v in expected.items() if k in state_dict and state_dict[k].shape != v.shape]
    problems = []
    for label, names in (("missing keys", missing), ("unexpected keys", unexpected),
                         ("shape mismatches", mismatched)):
        if names:
            more = f" and {len(names) - _SHOWN} more" if len(names) > _SHOWN else ""
            problems.append(f"{len(names)} {label} ({', '.join(names[:_SHOWN])}{more})")
    if problems:
        raise MvposeError(f"{source}: weights do not fit the model: {'; '.join(problems)}")


def load_checkpoint(path: str | Path, cameras=None) -> MultiViewPoseNet:
    """Model rebuilt from a project checkpoint's config and loaded strictly (eval mode).

    Geometric fusion kinds need heatmap-grid ``cameras`` here or ``model.fusion.set_cameras`` later.
    """
    payload = read_checkpoint(path)
    source = f"checkpoint '{path}'"
    with torch.device("meta"):  # shapes only, no memory: a hostile config cannot make us allocate a huge model
        outline = build_model(payload["config"], None, source=source)
    _raise_if_unfit(outline.state_dict(), payload["state_dict"], source)
    model = build_model(payload["config"], cameras, source=source)
    load_state_strict(model, payload["state_dict"], source)
    return model.eval()


def _official_state(src: str | Path | Mapping, source: str) -> dict[str, torch.Tensor]:
    obj = src if isinstance(src, Mapping) else _torch_load(Path(src))
    if isinstance(obj, Mapping) and isinstance(obj.get("state_dict"), Mapping):
        obj = obj["state_dict"]
    if not isinstance(obj, Mapping) or not obj or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise MvposeError(f"{source}: expected a state_dict (names -> tensors) or a dict with 'state_dict'")
    return {(k[len("module."):] if k.startswith("module.") else k): v for k, v in obj.items()}


def _infer_backbone(state: Mapping[str, torch.Tensor], source: str) -> BackboneConfig:
    """Architecture from tensor names and shapes of a SimpleBaselines state_dict."""
    try:
        width = state["conv1.weight"].shape[0]
        counts = tuple(
            1 + max((int(m.group(1)) for k in state if (m := re.match(rf"layer{i}\.(\d+)\.", k))), default=-1)
            for i in range(1, 5)
        )
        kind = "bottleneck" if "layer1.0.conv3.weight" in state else "basic"
        depth = next((d for d, spec in RESNET_SPECS.items() if spec == (kind, counts)), None)
        if depth is None:
            raise MvposeError(
                f"{source}: ResNet with {kind} blocks {counts} matches no depth in {sorted(RESNET_SPECS)}"
            )
        deconvs = [state[f"deconv_layers.{3 * i}.weight"] for i in range(6) if f"deconv_layers.{3 * i}.weight" in state]
        filters = {d.shape[1] for d in deconvs}
        if len(filters) > 1:
            raise MvposeError(f"{source}: deconvolutions with different widths {sorted(filters)} are not supported")
        final = state["final_layer.weight"]
        return BackboneConfig(
            depth=depth, num_joints=final.shape[0], base_width=width, deconv_layers=len(deconvs),
            deconv_filters=filters.pop() if filters else final.shape[1],
            deconv_kernel=deconvs[0].shape[2] if deconvs else 4,
            deconv_bias="deconv_layers.0.bias" in state, final_kernel=final.shape[2],
        )
    except KeyError as exc:
        raise MvposeError(f"{source}: backbone tensor {exc} is missing") from exc
    except IndexError as exc:  # a tensor with fewer dimensions than a convolution weight has
        raise MvposeError(f"{source}: a backbone tensor has the wrong number of dimensions ({exc})") from exc


def import_official(src: str | Path | Mapping, num_views: int = 4,
                    fusion_dtype: str = "float32") -> tuple[dict, dict[str, torch.Tensor], dict]:
    """Convert an official checkpoint (file or loaded mapping) to (model config, state_dict, info).

    info: source, backbone_tensors, fusion_pairs, num_joints, depth, heatmap_size, filled (BatchNorm
    counters added because the file had none). Raises MvposeError naming ``src`` on anything unexpected.
    """
    source = "official checkpoint" if isinstance(src, Mapping) else f"official checkpoint '{src}'"
    state = _official_state(src, source)
    has_prefix = any(k.startswith("resnet.") for k in state)
    backbone, fusion, other = {}, {}, []
    for key, value in state.items():
        if (match := _FUSION_KEY.match(key)) is not None:
            fusion[int(match.group(1))] = value
        elif has_prefix and key.startswith("resnet."):
            backbone[key[len("resnet."):]] = value
        elif not has_prefix and not key.startswith("aggre_layer."):
            backbone[key] = value
        else:
            other.append(key)
    if other:
        raise MvposeError(f"{source}: {len(other)} tensors are neither backbone nor fusion: {other[:_SHOWN]}")
    config = {"backbone": _infer_backbone(backbone, source).to_dict(), "fusion": None}
    filled = 0
    for key in [k for k in backbone if k.endswith(".running_mean")]:
        counter = key[: -len("running_mean")] + "num_batches_tracked"
        if counter not in backbone:
            backbone[counter] = torch.zeros((), dtype=torch.long)
            filled += 1
    out = {f"backbone.{k}": v for k, v in backbone.items()}
    heatmap_size = None
    if fusion:
        out["fusion.weight"], heatmap_size = _stack_fusion(fusion, num_views, fusion_dtype, source)
        config["fusion"] = {"kind": "dense", "num_views": num_views, "heatmap_size": list(heatmap_size),
                            "combination": "fixed", "self_weight": _OFFICIAL_WEIGHTS[0],
                            "other_weight": _OFFICIAL_WEIGHTS[1], "dtype": fusion_dtype}
    info = {"source": str(src) if not isinstance(src, Mapping) else "<mapping>", "backbone_tensors": len(backbone),
            "fusion_pairs": len(fusion), "num_joints": config["backbone"]["num_joints"],
            "depth": config["backbone"]["depth"], "heatmap_size": heatmap_size and list(heatmap_size),
            "filled": filled}
    return config, out, info


def convert_official_checkpoint(src: str | Path, dst: str | Path, num_views: int = 4,
                                fusion_dtype: str = "float32") -> dict:
    """Import ``src`` (``import_official``), load it strictly into the model it describes, save it at ``dst``.

    Returns import_official's info (``source`` included) with ``destination``; the saved meta holds it too.
    """
    config, state, info = import_official(src, num_views=num_views, fusion_dtype=fusion_dtype)
    model = build_model(config, source=f"official checkpoint '{src}'")
    load_state_strict(model, state, f"official checkpoint '{src}'")
    save_checkpoint(dst, model, meta={"imported_from": str(src), **{k: v for k, v in info.items() if k != "source"}})
    return {**info, "destination": str(dst)}


def _stack_fusion(fusion: dict[int, torch.Tensor], num_views: int, dtype: str, source: str):
    """Official per-pair matrices -> (P, HW, HW) in pair order, and the (h, w) heatmap size."""
    if dtype not in DTYPES:
        raise MvposeError(f"parameter 'fusion_dtype' must be one of {list(DTYPES)}, got '{dtype}'")
    count = len(fusion)
    if sorted(fusion) != list(range(count)):
        raise MvposeError(f"{source}: fusion indices must run 0..{count - 1}, got {sorted(fusion)[:_SHOWN * 2]}")
    if num_views < 2 or count != len(view_pairs(num_views)):
        fits = (1 + math.isqrt(1 + 4 * count)) // 2
        hint = f" (it fits {fits} views)" if fits * (fits - 1) == count else ""
        raise MvposeError(f"{source}: {count} fusion matrices do not fit --num-views {num_views}, which needs "
                          f"{num_views * (num_views - 1)}{hint}")
    if any(w.ndim != 2 for w in fusion.values()):
        raise MvposeError(f"{source}: fusion matrices must be 2-D (HW, HW), got shapes "
                          f"{[tuple(w.shape) for w in fusion.values()][:_SHOWN]}")
    hw = fusion[0].shape[0]
    side = math.isqrt(hw)
    bad = [k for k, w in fusion.items() if tuple(w.shape) != (hw, hw)]
    if bad or side * side != hw:
        raise MvposeError(f"{source}: fusion matrices must all be (HW, HW) with square heatmaps, got "
                          f"{[tuple(fusion[k].shape) for k in (bad or [0])][:_SHOWN]}")
    stacked = torch.empty(count, hw, hw, dtype=DTYPES[dtype])
    for k in range(count):
        stacked[k] = fusion[k]
    return stacked, (side, side)
