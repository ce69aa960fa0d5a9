"""The people graph on the shared real 4-camera clip (one performer and a bystander): BlazePose's own models.

``mvpose run --config config/graph_real_multi.yaml`` (people_2d_node ``blazepose_multi`` with tiles
for small people, people_node RPSM on each person's own keypoint maps, tracking, Kalman filter) on
the clip converted with ``mvpose convert video`` (made here when ``BAG`` is not given), recorded.
There is no 3D ground truth; per track, the figures of ``mvpose quality REC`` (``io.recorded_quality``,
``core.evaluation.people_quality``: each track against the detections it took, from the recorded
association ``/humans_3d/detections``; the 12 limb joints, confidence >= 0.5): ``frames``, median
reprojection overall and per camera (px), leave-one-view-out (px), bone-length std (mm), the frames each
camera saw them, left-right swaps. Also the run summary (sets/s, latency, people per set).

Run: ``.venv/bin/python bench/bench_people_real_clip.py [BAG] [--config YAML] [--out NAME]``. Writes
``bench/results/people_real_clip.json`` (or NAME there).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_result  # noqa: E402

from mvpose_ros.io.recorded_quality import assess_recording
from mvpose_ros.ros.graph import run_graph

REPO = Path(__file__).resolve().parents[1]
CLIP = REPO.parent / "shared" / "data" / "video" / "pose2sim_single"
CONFIG = REPO / "config" / "graph_real_multi.yaml"
#: The people keys of ``mvpose quality``'s report kept here.
PEOPLE_KEYS = ("persons", "persons_per_frame_median", "unmatched_detections_per_view", "people_association_sets",
               "people_runs", "people_match_gate_px")


def per_track(record: Path) -> dict:
    """``mvpose quality``'s people figures of the recording (each track against its own detections)."""
    report = assess_recording(record)
    return {key: report[key] for key in PEOPLE_KEYS}


def main(bag: str | None = None, config: Path = CONFIG, out: str = "people_real_clip.json") -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        if bag is None:
            bag = str(Path(tmp) / "clip")
            subprocess.run([sys.executable, "-m", "mvpose_ros.cli", "convert", "video", "--calibration",
                            str(REPO / "mvpose_ros" / "data" / "rigs" / "pose2sim_single.yaml"), "--videos",
                            *[str(CLIP / f"cam0{i}.mp4") for i in range(1, 5)], "--out", bag, "--quiet"],
                           check=True, cwd=REPO)
        record = Path(tmp) / "out"
        summary = run_graph(config, bag, record=record, domain_id=172)
        people = per_track(record)
    keys = ("frames_in", "poses_out", "sets_dropped", "poses_per_s", "latency_ms_median", "latency_ms_p95")
    result = {"clip": str(CLIP.relative_to(REPO.parent)), "config": str(Path(config).resolve().relative_to(REPO))
              if Path(config).resolve().is_relative_to(REPO) else str(config),
              "run": {k: summary[k] for k in keys},
              "people_per_set_median": summary["people"]["people_per_set_median"],
              "track_ids": summary["people"]["track_ids"], "quality": people}
    write_result(REPO / "bench" / "results" / out, result)
    print(result)
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bag", nargs="?")
    parser.add_argument("--config", type=Path, default=CONFIG)
    parser.add_argument("--out", default="people_real_clip.json", help="file name under bench/results/")
    cli = parser.parse_args()
    main(cli.bag, cli.config, cli.out)
