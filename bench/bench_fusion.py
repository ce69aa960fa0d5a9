"""Benchmark the fusion network on CPU: backbone forward, and each fusion variant's time and memory.

Fusion variants for 4 real H36M cameras (S11) at 32x32 and 64x64 heatmaps, 17 joints, batch 1:
dense float32 (geometric init, the baseline of every ratio), dense float16 / bfloat16 storage,
sparse epipolar band (2 px), epipolar gather (max and sum) and the geometry-conditioned band fusion.
Speeds are ratios against dense float32 in the same process; times are the fastest of the repeats.
Writes bench/results/fusion_cpu.json (or --output).

    .venv/bin/python bench/bench_fusion.py [--sizes 32 64] [--repeats 5] [--output PATH]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mvpose_ros.core.calibration import load_shipped_rig  # noqa: E402
from mvpose_ros.core.fusion.backbone import BackboneConfig, PoseResNet  # noqa: E402
from mvpose_ros.core.fusion.fusion_layer import CrossViewFusion, SparseCrossViewFusion, module_bytes  # noqa: E402
from mvpose_ros.core.fusion.geometric import EpipolarBandFusion, EpipolarFusion  # noqa: E402
from mvpose_ros.core.heatmaps.maps import render_gaussians  # noqa: E402

JOINTS = 17


def timed(fn, repeats: int) -> float:
    """Fastest of ``repeats`` calls after one warm-up (the least disturbed by other load on a shared machine)."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.min(times))


def heatmaps_for(cams, size: int) -> torch.Tensor:
    """(1, V, J, size, size) Gaussians at projections of random points in the capture volume."""
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(-1, 1, JOINTS), rng.uniform(-1, 1, JOINTS), rng.uniform(0.1, 1.8, JOINTS)])
    uv = np.stack([c.project(points) for c in cams])
    maps = render_gaussians(uv, size, size, sigma=size / 32)
    # Cut the far tails: subnormal floats there make CPU arithmetic many times slower, and network
    # outputs do not have them.
    return torch.from_numpy(np.where(maps > 1e-6, maps, 0.0).astype(np.float32))[None]


def bench_backbone(repeats: int) -> dict:
    torch.manual_seed(0)
    net = PoseResNet(BackboneConfig(depth=18, num_joints=JOINTS)).eval()
    images = torch.randn(4, 3, 128, 128)
    with torch.no_grad():
        seconds = timed(lambda: net(images), repeats)
        out_shape = list(net(images).shape)
    return {"model": "ResNet-18 SimpleBaselines, 3x256 deconv", "input": [4, 3, 128, 128], "output": out_shape,
            "params": sum(p.numel() for p in net.parameters()), "seconds_4_views": seconds}


def bench_size(size: int, repeats: int) -> dict:
    rig = load_shipped_rig("h36m_S11")
    cams = [c.scaled(size / c.width, size / c.height) for c in rig]
    x = heatmaps_for(cams, size)
    builders = {
        "dense_float32": lambda: CrossViewFusion.from_geometry(cams),
        "dense_float16": lambda: CrossViewFusion.from_geometry(cams, dtype="float16"),
        "dense_bfloat16": lambda: CrossViewFusion.from_geometry(cams, dtype="bfloat16"),
        "sparse_band2px": lambda: SparseCrossViewFusion.from_geometry(cams, band_px=2.0),
        "epipolar_max": lambda: EpipolarFusion.for_cameras(cams, reduce="max"),
        "epipolar_sum": lambda: EpipolarFusion.for_cameras(cams, reduce="sum"),
        "epipolar_band": lambda: EpipolarBandFusion.for_cameras(cams),
    }
    results, reference = {}, None
    for name, build in builders.items():
        start = time.perf_counter()
        layer = build().eval()
        setup = time.perf_counter() - start
        with torch.no_grad():
            seconds = timed(lambda layer=layer: layer(x), repeats)
            out = layer(x)
        if reference is None:
            reference = out
        entry = {"setup_seconds": setup, "forward_seconds": seconds, "bytes": module_bytes(layer),
                 "parameters": sum(p.numel() for p in layer.parameters())}
        if name.startswith(("dense", "sparse")) or name == "epipolar_sum":
            scale = float(reference.abs().max())
            entry["max_abs_diff_vs_dense_float32_rel"] = float((out.float() - reference).abs().max()) / scale
        if isinstance(layer, SparseCrossViewFusion):
            entry["nnz"] = layer.nnz
            entry["density"] = layer.nnz / (len(layer.pairs) * layer.num_pixels ** 2)
        results[name] = entry
        del layer
    base = results["dense_float32"]
    for entry in results.values():
        entry["speed_vs_dense_float32"] = base["forward_seconds"] / entry["forward_seconds"]
        entry["memory_vs_dense_float32"] = entry["bytes"] / base["bytes"]
    return {"heatmap": [size, size], "views": 4, "joints": JOINTS, "batch": 1, "variants": results}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[32, 64])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--output", type=Path, default=REPO / "bench" / "results" / "fusion_cpu.json")
    args = parser.parse_args()
    load_before = os.getloadavg()
    report = {
        "benchmark": "fusion",
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "machine": platform.node(), "cpu_count": os.cpu_count(), "torch_threads": torch.get_num_threads(),
        "python": platform.python_version(),
        "numpy": np.__version__, "torch": torch.__version__, "device": "cpu",
        "backbone": bench_backbone(args.repeats),
        "fusion": [bench_size(size, args.repeats) for size in args.sizes],
        "official_80x80_dense_bytes_float32": 12 * (80 * 80) ** 2 * 4,
    }
    # Other work on a shared machine disturbs the times: record how busy it was.
    report["load_average_1min"] = {"before": load_before[0], "after": os.getloadavg()[0]}
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(report, indent=2) + "\n")
    for block in report["fusion"]:
        for name, entry in block["variants"].items():
            size = f"{block['heatmap'][0]}x{block['heatmap'][1]}"
            print(f"{size} {name:15s} forward {entry['forward_seconds'] * 1e3:8.1f} ms"
                  f"  x{entry['speed_vs_dense_float32']:.2f}  {entry['bytes'] / 1e6:8.1f} MB"
                  f"  (x{entry['memory_vs_dense_float32']:.3f})  setup {entry['setup_seconds']:.2f} s")
    print(f"backbone {report['backbone']['model']}: {report['backbone']['seconds_4_views'] * 1e3:.0f} ms / 4 views")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
