"""``mvpose quality`` per person on two recordings of the people graph: each track against its own detections.

1. The synthetic two-person scene of ``bench_people_graph.py`` (the shipped walk and ``h36m_S1_posing_1``,
   S9's four cameras at 1000 px, ``config/graph_keypoints.yaml``: 3 px noise, 5 % missed joints, RPSM),
   recorded. Per track the ``persons`` entry; ``swapped``: each track judged against the other track's
   matched detections in the sets both are in (what a wrong association would score); ``keypoints_2d_gt``:
   the single-person figures of ``/human_pose_3d`` with ``--detections bag``, i.e. against person 0's 2D
   ground truth whichever person the longest-tracked one is (the reason ``auto`` uses ``people_2d`` in a
   people recording).
2. The shared real 4-camera clip (one performer, a bystander whom only cam01 and cam02 see;
   ``config/graph_real_multi.yaml``, BlazePose's own models), recorded: the ``persons`` entries.

Run: ``.venv/bin/python bench/bench_quality_people.py [--frames N] [--real-frames N]`` (100 / 100; 0 skips a
part). Writes ``bench/results/quality_people.json``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_result  # noqa: E402

from mvpose_ros.core.evaluation.people_quality import assess_person, person_evidence
from mvpose_ros.core.evaluation.quality import json_ready
from mvpose_ros.io.evidence import load_rig_from_bags
from mvpose_ros.io.people_evidence import read_people_evidence
from mvpose_ros.io.recorded_quality import assess_recording
from mvpose_ros.io.synthetic import SyntheticScene, load_motion, place_people, resolve_rig, write_synthetic_bag
from mvpose_ros.ros.graph import run_graph

REPO = Path(__file__).resolve().parents[1]
MOCAP = REPO.parent / "shared" / "data" / "mocap" / "h36m_S1_posing_1.npz"
CLIP = REPO.parent / "shared" / "data" / "video" / "pose2sim_single"
SINGLE_KEYS = ("frames", "detections", "reprojection_px_median", "reprojection_px_median_per_view", "loo_px_median")


def swapped(record: Path) -> dict:
    """Per ordered pair of tracks (a, b): a's poses against b's matched detections, in the sets both are in."""
    rig = load_rig_from_bags([record], None)
    people = read_people_evidence(record, len(rig), 17)
    tracks = person_evidence(people["ids"], people["poses"], people["people_2d"], rig)
    out = {}
    for a, own in tracks.items():
        for b, other in tracks.items():
            common, i, k = np.intersect1d(own["frames"], other["frames"], return_indices=True)
            if a != b and len(common):
                report = assess_person(own["poses"][i], other["points"][k], other["confidence"][k], rig)
                out[f"{a}_vs_{b}"] = {"sets": len(common), "reprojection_px_median": report["reprojection_px_median"],
                                      "reprojection_px_median_per_view": report["reprojection_px_median_per_view"]}
    return out


def synthetic(frames: int, folder: Path) -> dict:
    rig = resolve_rig("h36m:S9")
    placed = place_people([load_motion(), load_motion(MOCAP if MOCAP.exists() else "builtin")], rig)
    write_synthetic_bag(folder / "two", SyntheticScene(rig, placed[0], others=(placed[1],)), num_frames=frames,
                        stride=2)
    summary = run_graph(REPO / "config" / "graph_keypoints.yaml", folder / "two", record=folder / "rec_two",
                        domain_id=173)
    report = assess_recording(folder / "rec_two")
    bag = assess_recording(folder / "rec_two", detections="bag")
    return {"people": [m.name for m in placed], "frames": frames, "stride": 2, "config": "config/graph_keypoints.yaml",
            "run": {k: summary.get(k) for k in ("persons_mpjpe_mm", "id_switches", "missed_person_frames")},
            "single": {k: report[k] for k in SINGLE_KEYS}, "persons": report["persons"],
            "persons_per_frame_median": report["persons_per_frame_median"],
            "people_match_gate_px": report["people_match_gate_px"],
            "unmatched_detections_per_view": report["unmatched_detections_per_view"],
            "swapped": swapped(folder / "rec_two"),
            "keypoints_2d_gt": {k: bag[k] for k in SINGLE_KEYS}}


def real(frames: int, folder: Path) -> dict:
    subprocess.run([sys.executable, "-m", "mvpose_ros.cli", "convert", "video", "--calibration",
                    str(REPO / "mvpose_ros" / "data" / "rigs" / "pose2sim_single.yaml"), "--videos",
                    *[str(CLIP / f"cam0{i}.mp4") for i in range(1, 5)], "--max-frames", str(frames), "--out",
                    str(folder / "clip"), "--quiet"], check=True, cwd=REPO)
    run_graph(REPO / "config" / "graph_real_multi.yaml", folder / "clip", record=folder / "rec_clip", domain_id=174)
    report = assess_recording(folder / "rec_clip")
    return {"clip": str(CLIP.relative_to(REPO.parent)), "frames": frames, "config": "config/graph_real_multi.yaml",
            "single": {k: report[k] for k in SINGLE_KEYS}, "persons": report["persons"],
            "persons_per_frame_median": report["persons_per_frame_median"],
            "people_match_gate_px": report["people_match_gate_px"],
            "unmatched_detections_per_view": report["unmatched_detections_per_view"],
            "swapped": swapped(folder / "rec_clip")}


def main(frames: int = 100, real_frames: int = 100) -> dict:
    result = {}
    with tempfile.TemporaryDirectory() as tmp:
        if frames:
            result["synthetic"] = synthetic(frames, Path(tmp))
            print("synthetic", result["synthetic"], flush=True)
        if real_frames and CLIP.exists():
            result["real_clip"] = real(real_frames, Path(tmp))
            print("real_clip", result["real_clip"], flush=True)
    write_result(REPO / "bench" / "results" / "quality_people.json", json_ready(result))
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--real-frames", type=int, default=100)
    args = parser.parse_args()
    main(args.frames, args.real_frames)
