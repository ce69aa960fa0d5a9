"""The people graph on the shared real 4-camera clip (one performer and a bystander): BlazePose's own models.

``mvpose run --config config/graph_real_multi.yaml`` (people_2d_node ``blazepose_multi`` with tiles
for small people, people_node RPSM on each person's own keypoint maps, tracking, Kalman filter) on
the clip converted with ``mvpose convert video`` (made here when ``BAG`` is not given), recorded.
There is no 3D ground truth; per track, from the recording: ``frames`` it is published in, per camera
the median reprojection error (px) of its joints against the camera's best-fitting 2D person of the
same set (median over its joints of confidence >= 0.5) and the share of frames where one fits under
``fit_px`` (the camera sees that person), and the median over bones of the bone-length std (mm).
Also the run summary (sets/s, latency, people per set).

Run: ``.venv/bin/python bench/bench_people_real_clip.py [BAG] [--config YAML] [--out NAME]``. Writes
``bench/results/people_real_clip.json`` (or NAME there).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_result  # noqa: E402

from mvpose_ros.core.calibration.rig_yaml import rig_from_dict
from mvpose_ros.core.evaluation.quality import bone_length_std
from mvpose_ros.io.bag_schema import typestore
from mvpose_ros.ros.graph import run_graph

REPO = Path(__file__).resolve().parents[1]
CLIP = REPO.parent / "shared" / "data" / "video" / "pose2sim_single"
CONFIG = REPO / "config" / "graph_real_multi.yaml"
J = 17
FIT_PX = 60.0


def _messages(bag: Path) -> dict[str, list]:
    from rosbags.rosbag2 import Reader

    out: dict[str, list] = {}
    with Reader(bag) as reader:
        for conn, _, raw in reader.messages():
            if conn.topic.startswith(("/humans_3d/poses", "/humans_3d/ids", "/rig/calibration")) or \
                    conn.topic.endswith("/people_2d"):
                out.setdefault(conn.topic, []).append(typestore().deserialize_cdr(raw, conn.msgtype))
    return out


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def _label_stamp(msg) -> int:
    return next(int(d.label.split("=")[1]) for d in msg.layout.dim if d.label.startswith("stamp_ns="))


def per_track(record: Path) -> dict:
    """Frames, per-camera fit and reprojection, bone-length std of each track in the recording."""
    msgs = _messages(record)
    rig = rig_from_dict(yaml.safe_load(msgs["/rig/calibration"][0].data), "recording")
    poses = {_stamp(m): np.array([[p.position.x, p.position.y, p.position.z] for p in m.poses]).reshape(-1, J, 3)
             for m in msgs["/humans_3d/poses"]}
    ids = {_label_stamp(m): list(m.data) for m in msgs["/humans_3d/ids"]}
    cams = [f"/cam_{v}/people_2d" for v in range(len(rig))]
    seen = {}
    for v, topic in enumerate(cams):
        for m in msgs.get(topic, []):
            values = np.array([[p.position.x, p.position.y, p.position.z] for p in m.poses]).reshape(-1, J, 3)
            seen[(v, _stamp(m))] = values
    tracks: dict[int, dict] = {}
    for stamp in sorted(set(poses) & set(ids)):
        for k, track in enumerate(ids[stamp]):
            entry = tracks.setdefault(int(track), {"poses": [], "errors": [[] for _ in rig]})
            entry["poses"].append(poses[stamp][k])
            uv = rig.project(poses[stamp][k])  # (V, J, 2)
            for v in range(len(rig)):
                people = seen.get((v, stamp), np.zeros((0, J, 3)))
                if not len(people):
                    continue
                gap = np.linalg.norm(people[..., :2] - uv[v][None], axis=-1)
                gap = np.where(people[..., 2] >= 0.5, gap, np.nan)
                with np.errstate(all="ignore"):
                    best = np.nanmin(np.nanmedian(gap, axis=1)) if np.isfinite(gap).any() else np.nan
                entry["errors"][v].append(best)
    out = {}
    for track, entry in sorted(tracks.items()):
        errors = [np.array(e, dtype=float) for e in entry["errors"]]
        frames = len(entry["poses"])
        out[str(track)] = {
            "frames": frames,
            "camera_sees_share": [float(np.sum(e < FIT_PX) / frames) for e in errors],
            "reprojection_px_median_per_camera": [float(np.median(e[e < FIT_PX])) if np.any(e < FIT_PX) else None
                                                  for e in errors],
            "bone_length_std_mm_median": float(np.nanmedian(bone_length_std(np.stack(entry["poses"])))) * 1000,
        }
    return out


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
        tracks = per_track(record)
    keys = ("frames_in", "poses_out", "sets_dropped", "poses_per_s", "latency_ms_median", "latency_ms_p95")
    result = {"clip": str(CLIP.relative_to(REPO.parent)), "config": str(Path(config).resolve().relative_to(REPO))
              if Path(config).resolve().is_relative_to(REPO) else str(config),
              "fit_px": FIT_PX, "run": {k: summary[k] for k in keys},
              "people_per_set_median": summary["people"]["people_per_set_median"],
              "track_ids": summary["people"]["track_ids"], "tracks": tracks}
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
