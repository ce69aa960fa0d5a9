"""Where the people 2D stage's time goes inside one process, and whether threads or batches would help.

Three measurements on the shared real clip (``bench_people_profile.convert_clip``/``read_clip``), each in
this one process:
- ``gil``: a pure-Python counter thread runs beside LiteRT's ``invoke`` of the landmark model; its rate
  during the invokes against its rate alone says whether ``invoke`` releases the GIL (0 if it holds it).
  ``two_threads``: two interpreters invoked from two threads, wall and CPU seconds (CPU about twice the
  wall only where a second core is free);
- ``batch``: the landmark model resized to 1, 2 and 3 crops per invoke, milliseconds per crop;
- ``split``: ``cProfile`` of the 2D stage (``MultiPersonPose`` per camera, half-size decode, the yaml's
  parameters) on the clip's first ``--frames`` sets: the share of LiteRT's invoke, the JPEG decode, and
  everything else.

Run: ``.venv/bin/python bench/bench_people_2d_calls.py [--bag BAG] [--frames 40]``; writes
``bench/results/people_2d_calls.json``. Wall times on a shared host: compare within one run only.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_result  # noqa: E402
from bench_people_profile import CONFIG, convert_clip, read_clip  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def gil(calls: int = 30) -> dict:
    """Counter thread rate alone and during invokes; two interpreters on two threads."""
    from mvpose_ros.core.detectors.pose_landmarks import LandmarkModel

    models = [LandmarkModel(), LandmarkModel()]
    x = np.random.default_rng(0).random((1, 256, 256, 3), dtype=np.float32)
    for m in models:
        m.model(x)
    count, stop = [0], [False]

    def spin() -> None:
        while not stop[0]:
            count[0] += 1

    thread = threading.Thread(target=spin)
    thread.start()
    time.sleep(0.3)
    c0, tic = count[0], time.perf_counter()
    time.sleep(0.5)
    alone = (count[0] - c0) / (time.perf_counter() - tic)
    c0, tic = count[0], time.perf_counter()
    for _ in range(calls):
        models[0].model(x)
    wall = time.perf_counter() - tic
    during = (count[0] - c0) / wall
    stop[0] = True
    thread.join()
    solo_tic = time.perf_counter()
    for _ in range(calls):
        models[0].model(x)
    solo = (time.perf_counter() - solo_tic) / calls
    t0, tic = os.times(), time.perf_counter()
    threads = [threading.Thread(target=lambda m=m: [m.model(x) for _ in range(calls)]) for m in models]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    t1, both = os.times(), time.perf_counter() - tic
    return {"counter_rate_alone_per_s": alone, "counter_rate_during_invoke_per_s": during,
            "counter_share_during_invoke": during / alone, "invoke_ms_beside_counter": 1e3 * wall / calls,
            "invoke_ms_alone": 1e3 * solo,
            "two_threads": {"calls_each": calls, "wall_s": both,
                            "cpu_s": (t1.user - t0.user) + (t1.system - t0.system),
                            "ms_per_call_throughput": 1e3 * both / (2 * calls)}}


def batch(repeats: int = 10) -> dict:
    """Milliseconds per crop with 1, 2 and 3 crops per invoke of the landmark model."""
    from ai_edge_litert.interpreter import Interpreter

    from mvpose_ros.core.detectors.litert import LANDMARK_MODEL, shipped_model_path

    out = {}
    for size in (1, 2, 3):
        interpreter = Interpreter(model_path=str(shipped_model_path(LANDMARK_MODEL)), num_threads=1)
        index = interpreter.get_input_details()[0]["index"]
        interpreter.resize_tensor_input(index, [size, 256, 256, 3])
        interpreter.allocate_tensors()
        x = np.random.default_rng(0).random((size, 256, 256, 3), dtype=np.float32)
        interpreter.set_tensor(index, x)
        interpreter.invoke()
        best = float("inf")
        for _ in range(3):
            tic = time.perf_counter()
            for _ in range(repeats):
                interpreter.set_tensor(index, x)
                interpreter.invoke()
            best = min(best, (time.perf_counter() - tic) / (repeats * size))
        out[str(size)] = 1e3 * best
    return {"ms_per_crop_best_of_3": out}


def split(bag: Path, frames: int) -> dict:
    """The 2D stage profiled (cProfile) over the clip's first ``frames`` sets: invoke, decode and the rest."""
    from mvpose_ros.core.detectors.multi_person import MultiPersonPose
    from mvpose_ros.io.image_codec import decode_compressed

    two_d = yaml.safe_load(CONFIG.read_text())["people_2d_node"]["ros__parameters"]
    _, clip = read_clip(bag)
    clip = clip[:frames]
    keys = ("detect_every", "max_people", "tile_every", "tile_backoff")
    trackers = [MultiPersonPose(**{k: two_d[k] for k in keys if k in two_d}) for _ in clip[0]]
    profiler = cProfile.Profile()
    tic = time.perf_counter()
    profiler.enable()
    for stamps_jpegs in clip:
        for v, (_, jpeg) in enumerate(stamps_jpegs):
            trackers[v](decode_compressed(jpeg, "jpeg", f"cam_{v}", reduction=two_d.get("decode_reduction", 1)))
    profiler.disable()
    wall = time.perf_counter() - tic
    stats = pstats.Stats(profiler).stats
    own = {f"{Path(k[0]).name}:{k[2]}": v[2] for k, v in stats.items()}  # function -> seconds in itself
    total = sum(own.values())
    invoke = sum(s for k, s in own.items() if k.endswith(".Invoke") or "Invoke" in k)
    decode = sum(s for k, s in own.items() if "imdecode" in k)
    return {"sets": len(clip), "ms_per_set": 1e3 * wall / len(clip), "share_invoke": invoke / total,
            "share_jpeg_decode": decode / total, "share_rest": 1.0 - (invoke + decode) / total,
            "top_own_seconds": dict(sorted(own.items(), key=lambda kv: -kv[1])[:8])}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bag")
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--out", default="people_2d_calls.json")
    args = parser.parse_args()
    uptime = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(args.bag) if args.bag else convert_clip(Path(tmp) / "clip")
        result = {"uptime_before": uptime, "gil": gil(), "batch": batch(), "split": split(bag, args.frames)}
    result["uptime_after"] = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    print(result, flush=True)
    write_result(REPO / "bench" / "results" / args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
