"""Cameras that are not hardware-synchronized: what per-camera clock offsets and jitter cost the graph.

A synthetic bag (shipped S11 walking clip through the H36M S9 cameras at 1/4 size, 10 fps, raw images)
is rewritten with per-camera offsets and uniform jitter (``io.bag_retime``; the ground truth stays on
the mocap clock) and played through ``mvpose run`` (``ros.graph.run_graph``): the ground-truth 2D
stage draws each view at its own capture time, eval compares each pose with the ground truth
interpolated at its stamp (the set's earliest capture). Rows: synchronized (baseline, same process),
offsets 0/3/5/7 ms +-2 ms (inside the default 10 ms slop), offsets 0/15/30/40 ms +-3 ms with the slop
following the frame rate (``slop_periods: 0.5`` = 50 ms), the same with one camera's frame lost; each
with clean and with the seeded 'realistic' heatmap corruption, and each retimed bag with and without
fusion_node's ``motion_compensation`` (each view's heatmaps moved to the set's time along its own joint
tracks, ``core.timing.motion_compensation``). Without it, the MPJPE left over is the motion between
views captured up to ~45 ms apart.

Run: ``.venv/bin/python bench/bench_loose_sync.py [--frames 60]``. Writes ``bench/results/loose_sync.json``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import write_result  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ROWS = (("synchronized", None, 0.0, False), ("offsets 0/3/5/7 ms +-2 ms", (0.0, 0.003, 0.005, 0.007), 0.002, False),
        ("offsets 0/15/30/40 ms +-3 ms", (0.0, 0.015, 0.030, 0.040), 0.003, False),
        ("offsets 0/15/30/40 ms +-3 ms, cam_2 loses frame 10", (0.0, 0.015, 0.030, 0.040), 0.003, True))


def drop_frame(source: Path, target: Path, topic_prefix: str, frame: int) -> None:
    """Copy a bag without the messages of one camera's ``frame``-th image time."""
    from rosbags.rosbag2 import Reader, Writer

    with Reader(source) as reader, Writer(target, version=Writer.VERSION_LATEST) as writer:
        conns = {c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, rihs01=c.digest,
                                             offered_qos_profiles=c.ext.offered_qos_profiles)
                 for c in reader.connections}
        lost = sorted(t for c, t, _ in reader.messages() if c.topic == f"{topic_prefix}image_raw")[frame]
        for conn, stamp, raw in reader.messages():
            if not (conn.topic.startswith(topic_prefix) and stamp == lost):
                writer.write(conns[conn.id], stamp, raw)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--out", default=str(ROOT / "bench" / "results" / "loose_sync.json"))
    args = parser.parse_args()
    from mvpose_ros.ros.qos import use_shm_profile

    use_shm_profile()
    from mvpose_ros.io.bag_retime import retime_cameras
    from mvpose_ros.io.synthetic import SyntheticScene, load_motion, resolve_rig, write_synthetic_bag
    from mvpose_ros.ros.graph import run_graph

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        scene = SyntheticScene(resolve_rig("h36m:S9").scaled(0.25), load_motion())
        write_synthetic_bag(folder / "sync", scene, num_frames=args.frames, stride=5, image_format="raw")
        for corruption in ("none", "realistic"):
            for k, (name, offsets, jitter, lost) in enumerate(ROWS):
                bag = folder / "sync"
                if offsets is not None:
                    bag = folder / f"retimed_{k}"
                    if not bag.exists():
                        retime_cameras(folder / "sync", bag, offsets, jitter, seed=k)
                    if lost:
                        if not (folder / f"lost_{k}").exists():
                            drop_frame(bag, folder / f"lost_{k}", "/cam_2/", 10)
                        bag = folder / f"lost_{k}"
                follow = offsets is not None and max(offsets) > 0.010
                for compensate in (False, True) if offsets is not None else (False,):
                    config = folder / f"config_{corruption}_{follow}_{compensate}.yaml"
                    config.write_text(f"fusion_node:\n  ros__parameters:\n    corruption: {corruption}\n"
                                      f"    motion_compensation: {str(compensate).lower()}\n"
                                      + ("sync_node:\n  ros__parameters:\n    slop_periods: 0.5\n" if follow else ""))
                    rows.append(run_row(run_graph, config, bag, name, corruption, follow, compensate))
                    print(rows[-1], flush=True)
    write_result(Path(args.out), {"benchmark": "loose_sync", "frames": args.frames, "fps": 10.0,
                                  "rig": "h36m:S9 scaled 0.25", "motion": "shipped S11 walking", "rows": rows})


def run_row(run_graph, config: Path, bag: Path, name: str, corruption: str, follow: bool, compensate: bool) -> dict:
    """One ``mvpose run`` of ``bag`` under ``config``: poses, MPJPE, what sync and eval dropped."""
    tic = time.monotonic()
    summary = run_graph(config, bag, domain_id=97)
    return {"row": name, "corruption": corruption, "slop_periods": 0.5 if follow else 0.0,
            "motion_compensation": compensate,
            "frames_in": summary["frames_in"], "poses_out": summary["poses_out"],
            "mpjpe_mm": summary.get("mpjpe_mm"), "eval_frames": summary["eval"]["frames"],
            "eval_unmatched": summary["eval"]["unmatched"], "sync_slop_s": summary["sync"]["slop_s"],
            "sync_sets_dropped": summary["sync"]["sets_dropped"],
            "last_skew_ms": None if summary["sync"]["last_skew_s"] is None else summary["sync"]["last_skew_s"] * 1000,
            "wall_s": time.monotonic() - tic}


if __name__ == "__main__":
    main()
