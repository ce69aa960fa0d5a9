"""Where a set's time goes in the people graph on the shared real 4-camera clip (1088x1920, JPEG).

The stages people_2d_node and people_node run per set, called here directly on the clip's frames
(one thread, no DDS), each timed on its own: per camera the JPEG decode (full size, and the reduced-
size decode ``IMREAD_REDUCED_COLOR_2`` for comparison), the person detector (whole frame and tiles),
the landmark model per person crop, the conversion of a camera's people to its ``people_2d`` message
and back (``people_msgs``, CDR serialization both ways); then per set the association and the per-person
3D stage with tracking and filter (``PeopleEstimator``); sync and DDS are not timed here (their CPU per
process is in ``bench_people_speed.py``). Configurations: ``config/graph_real_multi.yaml`` as it is
(``config``), the same with full-size decode (``full_size_decode``: the 2D stage before
``decode_reduction``), the same with the tile search at a constant pace (``no_tile_backoff``: before
``tile_backoff``), and, when given, the overrides (``changed``: ``--detect-every``, ``--tile-every``,
``--reduce``). ``--loops`` plays the clip that many times (stamps moved on, as a long run would see it:
the tile search's slow-down needs a few sweeps).
``ms_per_set`` is the sum over a set's cameras (``per_camera_ms_per_set`` each camera's, with its
people per set); ``calls_per_set`` how often each model ran; one thread, wall time.

Run: ``.venv/bin/python bench/bench_people_profile.py [--bag BAG] [--out NAME]``; without a bag the clip
is converted first. Writes ``bench/results/people_profile.json``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_result  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
CLIP = REPO.parent / "shared" / "data" / "video" / "pose2sim_single"
CONFIG = REPO / "config" / "graph_real_multi.yaml"
J = 17


def convert_clip(out: Path) -> Path:
    """The shared clip as a bag of JPEG CompressedImages (``mvpose convert video``)."""
    subprocess.run([sys.executable, "-m", "mvpose_ros.cli", "convert", "video", "--calibration",
                    str(REPO / "mvpose_ros" / "data" / "rigs" / "pose2sim_single.yaml"), "--videos",
                    *[str(CLIP / f"cam0{i}.mp4") for i in range(1, 5)], "--out", str(out), "--quiet"],
                   check=True, cwd=REPO)
    return out


def read_clip(bag: Path) -> tuple[object, list[list[tuple[int, bytes]]]]:
    """(rig, per frame the 4 cameras' (stamp ns, JPEG bytes)) of a converted clip."""
    from rosbags.rosbag2 import Reader

    from mvpose_ros.io.bag_reader import BagReader
    from mvpose_ros.io.bag_schema import typestore

    with BagReader(bag) as reader:
        rig = reader.rig
    per_cam: dict[int, list] = defaultdict(list)
    with Reader(bag) as reader:
        for conn, _, raw in reader.messages():
            if conn.topic.startswith("/cam_") and conn.topic.endswith("/image_raw/compressed"):
                msg = typestore().deserialize_cdr(raw, conn.msgtype)
                stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                per_cam[int(conn.topic.split("/")[1].split("_")[1])].append((stamp, bytes(msg.data)))
    frames = list(zip(*(per_cam[v] for v in range(len(rig)))))
    return rig, frames


class _Timed:
    """Wraps a detector or landmark model: the same calls, each one's wall time added to ``seconds[name]``."""

    def __init__(self, inner, method: str, seconds: dict, name: str, camera: dict) -> None:
        self._inner, self._method, self._seconds, self._name, self._camera = inner, method, seconds, name, camera

    def __getattr__(self, attr):
        target = getattr(self._inner, attr)
        if attr != self._method:
            return target

        def timed(*args, **kwargs):
            tic = time.perf_counter()
            try:
                return target(*args, **kwargs)
            finally:
                tile = args[1] if len(args) > 1 else kwargs.get("tile")
                key = "tile" if self._name == "detector" and tile is not None else self._name
                spent = time.perf_counter() - tic
                self._seconds[key] += spent
                self._seconds[f"{key}_calls"] += 1
                self._camera["seconds"][self._camera["cam"]][key] += spent
                self._camera["seconds"][self._camera["cam"]][f"{key}_calls"] += 1

        return timed


def _graph_values() -> tuple[dict, dict]:
    config = yaml.safe_load(CONFIG.read_text())
    return config["people_2d_node"]["ros__parameters"], config["people_node"]["ros__parameters"]


def profile(rig, frames, detect_every: int, tile_every: int, reduce: int, threads: int = 1,
            tile_backoff: int = 1) -> dict:
    """Per-stage milliseconds per set over the clip with one configuration of the 2D stage."""
    from geometry_msgs.msg import PoseArray
    from rclpy.serialization import deserialize_message, serialize_message

    from mvpose_ros.core.detectors.multi_person import MultiPersonPose
    from mvpose_ros.core.detectors.pose_detector import PersonDetector
    from mvpose_ros.core.detectors.pose_landmarks import LandmarkModel
    from mvpose_ros.core.geometry.camera import CameraRig
    from mvpose_ros.core.people.association import associate
    from mvpose_ros.core.people.estimator import PeopleEstimator
    from mvpose_ros.core.pose3d.limb_priors import LimbPriors
    from mvpose_ros.io.image_codec import decode_compressed
    from mvpose_ros.ros.graph_params import RPSM_PARAMS, rpsm_config
    from mvpose_ros.ros.people_msgs import people_2d_message, people_2d_to_numpy
    from mvpose_ros.ros.sync import ns_to_stamp

    two_d, three_d = _graph_values()
    seconds: dict = defaultdict(float)
    camera = {"cam": 0, "seconds": [defaultdict(float) for _ in rig]}
    detector = _Timed(PersonDetector(two_d.get("min_detection_score", 0.5), max_people=10, num_threads=threads),
                      "detect", seconds, "detector", camera)
    landmarks = _Timed(LandmarkModel(num_threads=threads), "run", seconds, "landmarks", camera)
    trackers = [MultiPersonPose(detect_every=detect_every, max_people=two_d["max_people"], tile_every=tile_every,
                                tile_backoff=tile_backoff,
                                detector=detector, landmark_model=landmarks) for _ in rig]
    values = {s.name: s.default for s in RPSM_PARAMS}
    estimator = PeopleEstimator(three_d["method"], rpsm=rpsm_config(values), priors=LimbPriors.default(),
                                threshold_px=three_d["threshold_px"], min_confidence=three_d["min_confidence"],
                                grid_size=(three_d["heatmap_width"], three_d["heatmap_height"]),
                                sigma=three_d["sigma"])
    full_rig = CameraRig(tuple(rig))
    people_per_view = []
    for stamps_jpegs in frames:
        points, confs = [], []
        for v, (stamp, jpeg) in enumerate(stamps_jpegs):
            camera["cam"] = v
            tic = time.perf_counter()
            image = decode_compressed(jpeg, "jpeg", f"cam_{v}")
            seconds["decode_full"] += time.perf_counter() - tic
            camera["seconds"][v]["decode_full"] += time.perf_counter() - tic
            tic = time.perf_counter()
            _ = decode_compressed(jpeg, "jpeg", f"cam_{v}", reduction=2)
            seconds["decode_reduced_2"] += time.perf_counter() - tic
            camera["seconds"][v]["decode_reduced_2"] += time.perf_counter() - tic
            if reduce > 1:
                image = decode_compressed(jpeg, "jpeg", f"cam_{v}", reduction=reduce)
            tic = time.perf_counter()
            people = trackers[v](image)
            seconds["tracker_total"] += time.perf_counter() - tic
            pts = np.stack([p.landmarks.h36m17[0] for p in people]) if people else np.zeros((0, J, 2))
            pts = pts * reduce + 0.5 * (reduce - 1)  # reduced pixel centre -> full-size pixel centre
            cf = np.stack([p.landmarks.h36m17[1] for p in people]) if people else np.zeros((0, J))
            tic = time.perf_counter()
            raw = serialize_message(people_2d_message(pts, cf, ns_to_stamp(stamp), f"cam_{v}"))
            back = people_2d_to_numpy(deserialize_message(raw, PoseArray), f"/cam_{v}/people_2d", J)
            seconds["message_roundtrip"] += time.perf_counter() - tic
            camera["seconds"][v]["message_roundtrip"] += time.perf_counter() - tic
            camera["seconds"][v]["people"] += len(people)
            points.append(back[0])
            confs.append(back[1])
            people_per_view.append(len(people))
        tic = time.perf_counter()
        associate(points, confs, full_rig, three_d["threshold_px"], 2, three_d["min_confidence"])
        seconds["association"] += time.perf_counter() - tic
        tic = time.perf_counter()
        estimator(stamps_jpegs[0][0] * 1e-9, points, confs, full_rig)
        seconds["people_estimator_total"] += time.perf_counter() - tic
    n = len(frames)
    timed = {k: 1e3 * v / n for k, v in seconds.items() if not k.endswith("_calls")}
    calls = {k[:-6]: v / n for k, v in seconds.items() if k.endswith("_calls")}
    timed["3d_and_tracking_after_association"] = timed["people_estimator_total"] - timed["association"]
    timed["tracker_other"] = timed["tracker_total"] - sum(timed.get(k, 0.0) for k in ("detector", "tile", "landmarks"))
    per_camera = {f"cam_{v}": {k: (v_ / n if k.endswith("_calls") or k == "people" else 1e3 * v_ / n)
                               for k, v_ in sorted(cam.items())} for v, cam in enumerate(camera["seconds"])}
    return {"detect_every": detect_every, "tile_every": tile_every, "tile_backoff": tile_backoff, "reduce": reduce,
            "sets": n,
            "per_camera_ms_per_set": per_camera,
            "ms_per_set": timed, "calls_per_set": calls,
            "ms_per_call": {k: timed[k] / calls[k] for k in calls if calls[k]},
            "view_people_per_set": float(np.sum(people_per_view) / n)}


def looped(frames: list, loops: int) -> list:
    """The clip's frames ``loops`` times in a row, stamps moved on by the clip's length each time."""
    stamps = [f[0][0] for f in frames]
    span = stamps[-1] - stamps[0] + (stamps[-1] - stamps[0]) // max(1, len(stamps) - 1)
    return [[(stamp + k * span, jpeg) for stamp, jpeg in f] for k in range(loops) for f in frames]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bag")
    parser.add_argument("--detect-every", type=int, default=None)
    parser.add_argument("--tile-every", type=int, default=None)
    parser.add_argument("--reduce", type=int, default=1)
    parser.add_argument("--loops", type=int, default=1)
    parser.add_argument("--configs", nargs="+", default=None, help="run only these (default: all)")
    parser.add_argument("--out", default="people_profile.json")
    args = parser.parse_args()
    two_d, _ = _graph_values()
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(args.bag) if args.bag else convert_clip(Path(tmp) / "clip")
        rig, frames = read_clip(bag)
    frames = looped(frames, args.loops)
    every, tiles, backoff = two_d["detect_every"], two_d["tile_every"], two_d.get("tile_backoff", 1)
    configs = {"full_size_decode": (every, tiles, 1, backoff),
               "no_tile_backoff": (every, tiles, two_d.get("decode_reduction", 1), 1),
               "config": (every, tiles, two_d.get("decode_reduction", 1), backoff)}
    if args.detect_every or args.tile_every is not None or args.reduce > 1:
        configs["changed"] = (args.detect_every or every, tiles if args.tile_every is None else args.tile_every,
                              args.reduce, backoff)
    configs = {k: v for k, v in configs.items() if args.configs is None or k in args.configs or k == "changed"}
    uptime = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    result = {"clip": str(CLIP.relative_to(REPO.parent)), "config": str(CONFIG.relative_to(REPO)),
              "loops": args.loops, "uptime_before": uptime, "runs": {}}
    for name, (every, tiles, reduce, backoff) in configs.items():
        result["runs"][name] = profile(rig, frames, every, tiles, reduce, tile_backoff=backoff)
        print(name, result["runs"][name]["ms_per_set"], result["runs"][name]["calls_per_set"], flush=True)
    result["uptime_after"] = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    write_result(REPO / "bench" / "results" / args.out, result)
    return 0

if __name__ == "__main__":
    sys.exit(main())
