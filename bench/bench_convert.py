"""Throughput and peak memory of `mvpose convert synthetic`: a 4-camera 1000x1000 scene into sqlite3 and mcap bags.

Same process, same rendered scene (built-in H36M S11 walking clip, played back and forth past its 500
frames; the H36M S9 cameras with 1000x1000 images; two occluders), four cases run in turn:

- ``render``: rendering only (the images are made and dropped): the converter's compute cost;
- ``raw``: render + write the raw RGB bytes to one flat file: the baseline for disk cost;
- ``sqlite3`` and ``mcap``: the full converter (``write_synthetic_bag``, no compression).

Reported per case: frames/s, ratio to the ``raw`` baseline, bag size, and peak RSS of the case (Linux:
VmHWM after resetting it through /proc/self/clear_refs) plus RSS after 25 %, 50 % and 100 % of the frames,
which shows whether memory stays flat in sequence length. 1,000 frames x 4 x 3 MB is 12 GB per bag, so the
default is 200 frames (``--frames 1000`` for the full run). Bags go to a temporary folder and are deleted.

Run: ``.venv/bin/python bench/bench_convert.py [--frames N]``. Writes ``bench/results/convert.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from importlib.metadata import version
from pathlib import Path

import numpy as np
from _common import environment

from mvpose_ros.core.calibration import load_rig, with_image_sizes
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.synthetic import SyntheticScene, load_motion, place_occluders, resolve_rig, write_synthetic_bag

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results" / "convert.json"
H36M_JSON = ROOT.parent / "shared" / "data" / "cameras" / "h36m_cameras.json"
SIZE = 1000


def rss_mb(field: str = "VmRSS") -> float:
    """Current (VmRSS) or peak (VmHWM) resident memory in MiB; ru_maxrss where /proc is missing."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def reset_peak() -> bool:
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def make_scene(frames: int) -> SyntheticScene:
    try:
        rig = resolve_rig("h36m:S9")
    except MvposeError:
        rig = load_rig(H36M_JSON, subject="S9")
    # 54138969 and 60457274 are 1000x1002; make all four 1000x1000 as the brief asks (K kept: a 2-row crop).
    rig = with_image_sizes(rig, {name: (SIZE, SIZE) for name in rig.names})
    motion = load_motion("builtin")
    # The clip has 500 frames: play it forwards and backwards (ping-pong) until there are enough.
    cycle = np.concatenate([motion.joints, motion.joints[-2:0:-1]])
    repeats = -(-frames // len(cycle))
    motion = replace(motion, joints=np.concatenate([cycle] * repeats)[: max(frames, 1)])
    return SyntheticScene(rig, motion, place_occluders(2, motion, rig, seed=0))


class RssProbe:
    """Samples RSS at given frame counts while a case runs (called once per frame)."""

    def __init__(self, total: int) -> None:
        self.marks = {max(1, total // 4): "25%", max(1, total // 2): "50%", total: "100%"}
        self.samples: dict[str, float] = {}
        self.count = 0

    def tick(self) -> None:
        self.count += 1
        if self.count in self.marks:
            self.samples[self.marks[self.count]] = round(rss_mb(), 1)


def run_case(name: str, scene: SyntheticScene, frames: int, workdir: Path) -> dict:
    probe = RssProbe(frames)
    reset_peak()
    start = time.perf_counter()
    size = 0
    if name in ("render", "raw"):
        raw_path = workdir / "raw.bin"
        with open(raw_path, "wb") if name == "raw" else open(os.devnull, "wb") as sink:
            for frame in scene.frames(frames, stride=1):
                if name == "raw":
                    for image in frame.images:
                        sink.write(image.tobytes())
                probe.tick()
        size = raw_path.stat().st_size if name == "raw" else 0
        raw_path.unlink(missing_ok=True)
    else:
        bag = workdir / f"bag_{name}"
        original = scene.render

        def render_and_tick(joints):  # count frames as the converter renders them
            probe.tick()
            return original(joints)

        scene.render = render_and_tick
        try:
            write_synthetic_bag(bag, scene, frames, storage=name)
        finally:
            scene.render = original
        size = sum(p.stat().st_size for p in bag.iterdir())
        shutil.rmtree(bag)
    seconds = time.perf_counter() - start
    return {
        "frames": frames,
        "seconds": round(seconds, 3),
        "frames_per_s": round(frames / seconds, 2),
        "output_mb": round(size / 2**20, 1),
        "peak_rss_mb": round(rss_mb("VmHWM"), 1),
        "rss_mb_at": probe.samples,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    scene = make_scene(args.frames)
    scene.render(scene.motion.joints[0])  # warm up cv2 and numpy
    results = {}
    with tempfile.TemporaryDirectory(prefix="bench_convert_") as tmp:
        for case in ("render", "raw", "sqlite3", "mcap"):
            results[case] = run_case(case, scene, args.frames, Path(tmp))
            print(case, results[case], file=sys.stderr)
    baseline = results["raw"]["frames_per_s"]
    for case in results.values():
        case["speed_vs_raw"] = round(case["frames_per_s"] / baseline, 3)
    report = {
        "benchmark": "convert synthetic: 4 cameras 1000x1000, H36M S9 rig, built-in walking clip, 2 occluders",
        **environment(),
        "rosbags": version("rosbags"),
        "frames": args.frames,
        "note": "1000 frames would write 12 GB per bag; default run is 200 frames" if args.frames < 1000 else "",
        "peak_rss_method": "VmHWM after /proc/self/clear_refs reset" if reset_peak() else "ru_maxrss (process peak)",
        "cases": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
