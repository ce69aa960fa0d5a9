"""Throughput of the pivot-based approximate-time policy against a product-search baseline.

The baseline does what message_filters' Python ApproximateTimeSynchronizer does: after every message it
walks the product of all queued stamps for a combination within slop (first found wins; it and older
messages leave the queues). Both run in this process on the same seeded stream: 30 Hz cameras with
+-3 ms jitter, 5% of frames lost at random per camera, per-frame random camera order, and one camera
delivering 3 frames late (so queues hold several messages, as on a busy host). Reports sets/s (sets
emitted per second of wall time), the ratio, and the sets each found (they should agree closely).
Also times the full CameraSynchronizer (Image + CameraInfo pairing, lock, callback).

Run: ``.venv/bin/python bench/bench_sync.py`` (about 15 s). Writes ``bench/results/sync_policy.json``.
"""

from __future__ import annotations

import itertools
import json
import os
import platform
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from mvpose_ros.core.timing.sync_policy import ApproximateTimePolicy, CameraSynchronizer

OUT = Path(__file__).resolve().parents[1] / "bench" / "results" / "sync_policy.json"
SEED = 11
PERIOD_NS = 33_333_333
SLOP = 0.010
QUEUE = 10
LATE_FRAMES = 3


def make_stream(num_cameras: int, frames: int, seed: int = SEED) -> list[tuple[int, int]]:
    """(camera, stamp_ns) events in arrival order."""
    rng = np.random.default_rng(seed)
    stamps = np.arange(frames)[None] * PERIOD_NS + rng.uniform(-3e6, 3e6, (num_cameras, frames)).astype(np.int64)
    kept = rng.random((num_cameras, frames)) >= 0.05
    events = []
    for frame in range(frames + LATE_FRAMES):
        for cam in rng.permutation(num_cameras):
            source = frame - LATE_FRAMES if cam == num_cameras - 1 else frame
            if 0 <= source < frames and kept[cam, source]:
                events.append((int(cam), int(stamps[cam, source])))
    return events


class ProductSearchSync:
    """Baseline: search the product of queued stamps after every message."""

    def __init__(self, num_inputs: int, slop: float, queue_size: int) -> None:
        self.slop_ns = round(slop * 1e9)
        self.queue_size = queue_size
        self.queues: list[dict[int, object]] = [{} for _ in range(num_inputs)]

    def add(self, index: int, stamp_ns: int, item: object) -> list[tuple[int, ...]]:
        queue = self.queues[index]
        queue[stamp_ns] = item
        if len(queue) > self.queue_size:
            del queue[min(queue)]
        sets = []
        while all(self.queues):
            found = None
            for combo in itertools.product(*[sorted(q) for q in self.queues]):
                if max(combo) - min(combo) <= self.slop_ns:
                    found = combo
                    break
            if found is None:
                break
            for q, stamp in zip(self.queues, found):
                for old in [s for s in q if s <= stamp]:
                    del q[old]
            sets.append(found)
        return sets


def run_policy(events: list[tuple[int, int]], num_cameras: int) -> tuple[int, float]:
    policy = ApproximateTimePolicy(num_cameras, SLOP, QUEUE)
    start = time.perf_counter()
    count = sum(len(policy.add(cam, stamp, None)) for cam, stamp in events)
    return count, time.perf_counter() - start


def run_baseline(events: list[tuple[int, int]], num_cameras: int) -> tuple[int, float]:
    baseline = ProductSearchSync(num_cameras, SLOP, QUEUE)
    start = time.perf_counter()
    count = sum(len(baseline.add(cam, stamp, None)) for cam, stamp in events)
    return count, time.perf_counter() - start


def run_synchronizer(events: list[tuple[int, int]], num_cameras: int) -> tuple[int, float]:
    names = [f"cam_{i}" for i in range(num_cameras)]
    sync = CameraSynchronizer(names, SLOP, QUEUE)
    got = []
    sync.register_callback(got.append)
    start = time.perf_counter()
    for cam, stamp in events:
        sync.add_image(names[cam], stamp, "image")
        sync.add_info(names[cam], stamp, "info")
    return len(got), time.perf_counter() - start


def main() -> int:
    results = {}
    for num_cameras, baseline_frames in ((4, 3000), (8, 60)):
        events = make_stream(num_cameras, 6000)
        sets, seconds = run_policy(events, num_cameras)
        full_sets, full_seconds = run_synchronizer(events, num_cameras)
        short = make_stream(num_cameras, baseline_frames)
        base_sets, base_seconds = run_baseline(short, num_cameras)
        short_sets, short_seconds = run_policy(short, num_cameras)
        results[f"{num_cameras}_cameras"] = {
            "frames": 6000,
            "policy_sets": sets,
            "policy_sets_per_s": sets / seconds,
            "synchronizer_sets": full_sets,
            "synchronizer_sets_per_s": full_sets / full_seconds,
            "baseline_frames": baseline_frames,
            "baseline_sets": base_sets,
            "baseline_sets_per_s": base_sets / base_seconds,
            "policy_sets_same_stream": short_sets,
            "policy_sets_per_s_same_stream": short_sets / short_seconds,
            "speedup_vs_product_search": (short_sets / short_seconds) / (base_sets / base_seconds),
        }
        print(num_cameras, "cameras:", json.dumps(results[f"{num_cameras}_cameras"], indent=1))
    report = {
        "benchmark": "sync_policy",
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": platform.node(),
        "cpu_count": os.cpu_count(),
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "torch": _torch_version(),
        "settings": {"slop_s": SLOP, "queue_size": QUEUE, "period_s": PERIOD_NS * 1e-9, "jitter_s": 0.003,
                     "loss": 0.05, "late_frames": LATE_FRAMES, "seed": SEED},
        "results": results,
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {OUT}")
    return 0


def _torch_version() -> str | None:
    try:
        import torch
    except ImportError:
        return None
    return torch.__version__


if __name__ == "__main__":
    sys.exit(main())
