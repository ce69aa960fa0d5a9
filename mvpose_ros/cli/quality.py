"""`mvpose quality RECORDED_BAG`: label-free quality of recorded 3D poses against 2D evidence.

The recorded bag holds ``/human_pose_3d`` (PoseArray, world metres, header stamp = capture stamp). Images,
2D topics and the rig come from the recorded bag or from ``--input`` (the dataset bag that was played):
images are ``/cam_<i>/image_raw`` or, in a graph recording, ``/cam_<i>/sync/image_raw``, matched to poses
by header stamp. The 2D evidence (``--detections``):

``auto``       ``/cam_<i>/keypoints_2d_gt`` when every camera has it (synthetic bags), else BlazePose;
``bag``        those 2D topics (visibility = confidence);
``blazepose``  MediaPipe BlazePose run on the images (static image mode), cached in ``--cache`` (.npz).

Figures: see ``core.quality``. ``--out DIR`` writes per-view overlays of a few frames (reprojected skeleton
over the image, detections joined to it by red residual lines) and a 3D plot (matplotlib, Agg).
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np
import yaml

from mvpose_ros.core.detectors.cache import read_detection_cache, write_detection_cache
from mvpose_ros.core.evaluation.quality import LIMB_JOINTS, assess, draw_overlay, json_ready
from mvpose_ros.core.skeleton import H36M17
from mvpose_ros.errors import MvposeError

__all__ = ["register", "run", "read_evidence"]

POSE_TOPIC = "/human_pose_3d"
_IMAGE = re.compile(r"^/cam_(\d+)/(sync/)?image_raw$")
_KP2D = re.compile(r"^/cam_(\d+)/keypoints_2d_gt$")
_OVERLAY_FRAMES = 3
_OVERLAY_HEIGHT = 960


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``quality`` subcommand."""
    p = subparsers.add_parser("quality", help="label-free quality of recorded 3D poses (reprojection, bones, LOO)",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("bag", type=Path, metavar="RECORDED_BAG", help="bag with /human_pose_3d")
    p.add_argument("--input", type=Path, default=None, help="dataset bag with the images / 2D topics / rig")
    p.add_argument("--rig", type=Path, default=None, help="calibration file when no bag holds /rig/calibration")
    p.add_argument("--detections", choices=("auto", "bag", "blazepose"), default="auto")
    p.add_argument("--cache", type=Path, default=None, help="BlazePose detections cache (.npz)")
    p.add_argument("--joints", choices=("limbs", "all"), default="limbs",
                   help="joints the pixel figures use (default: the 12 limb joints)")
    p.add_argument("--min-confidence", type=float, default=0.5)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", type=Path, default=None, help="folder for overlay PNGs, a 3D plot and quality.json")
    p.set_defaults(func=run)


def _open(path: Path):
    from rosbags.rosbag2 import Reader

    if not path.exists():
        raise MvposeError(f"bag '{path}' does not exist")
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # rosbags raises several types for unreadable bags
        raise MvposeError(f"cannot open bag '{path}': {exc}") from exc
    return reader


def _stamp(msg: object) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _positions(msg: object) -> np.ndarray:
    return np.array([(p.position.x, p.position.y, p.position.z) for p in msg.poses], dtype=np.float64).reshape(-1, 3)


def _image(msg: object, topic: str) -> np.ndarray:
    if msg.encoding not in ("rgb8", "bgr8"):
        raise MvposeError(f"topic {topic}: image encoding '{msg.encoding}' is not rgb8 or bgr8")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    image = np.asarray(msg.data, dtype=np.uint8).reshape(h, step)[:, : 3 * w].reshape(h, w, 3)
    return image[..., ::-1] if msg.encoding == "bgr8" else image


def _load_rig(bags: list[Path], rig_path: Path | None):
    from mvpose_ros.core.calibration import load_rig
    from mvpose_ros.core.calibration.rig_yaml import rig_from_dict
    from mvpose_ros.io.bag_schema import RIG_TOPIC, STRING_TYPE, typestore

    if rig_path is not None:
        return load_rig(rig_path)
    for path in bags:
        reader = _open(path)
        try:
            conns = [c for c in reader.connections if c.topic == RIG_TOPIC]
            for _, _, raw in reader.messages(conns) if conns else ():  # rosbags reads every topic for []
                text = typestore().deserialize_cdr(raw, STRING_TYPE).data
                return rig_from_dict(yaml.safe_load(text), f"bag '{path}' topic {RIG_TOPIC}")
        finally:
            reader.close()
    raise MvposeError(f"no bag of {[str(b) for b in bags]} holds {RIG_TOPIC}; pass the calibration with --rig")


def read_evidence(bag: Path, input_bag: Path | None, rig_path: Path | None, detections: str = "auto",
                  cache: Path | None = None, keep_stamps: int = _OVERLAY_FRAMES) -> dict:
    """Poses, 2D evidence, rig and a few images from the bags (see the module docstring).

    Returns {rig, stamps (F,), poses (F, J, 3), points (F, V, J, 2), confidence (F, V, J), source,
    images {frame index: [V RGB images]}}. Frames are the stamps at which every camera has an image (or
    2D topic); a pose of another stamp is ignored. Raises MvposeError naming the bag or topic.
    """
    from mvpose_ros.io.bag_schema import typestore

    bags = [bag] + ([input_bag] if input_bag is not None else [])
    rig = _load_rig(bags, rig_path)
    V = len(rig)
    ts = typestore()
    poses: dict[int, np.ndarray] = {}
    kp2d: dict[tuple[int, int], np.ndarray] = {}
    image_topics: dict[int, list[tuple[Path, object]]] = {}
    for path in bags:  # pass 1: everything but images (small)
        reader = _open(path)
        try:
            small = []
            for c in reader.connections:
                m_img, m_kp = _IMAGE.match(c.topic), _KP2D.match(c.topic)
                if m_img and int(m_img.group(1)) < V:
                    image_topics.setdefault(int(m_img.group(1)), []).append((path, c))
                elif c.topic == POSE_TOPIC or (m_kp and int(m_kp.group(1)) < V):
                    small.append(c)
            for conn, _, raw in reader.messages(small) if small else ():
                msg = ts.deserialize_cdr(raw, conn.msgtype)
                if conn.topic == POSE_TOPIC:
                    poses[_stamp(msg)] = _positions(msg)
                else:
                    kp2d[(_stamp(msg), int(_KP2D.match(conn.topic).group(1)))] = _positions(msg)
        finally:
            reader.close()
    if not poses:
        raise MvposeError(f"bag '{bag}' has no messages on {POSE_TOPIC}")
    has_2d = {v for _, v in kp2d}
    if detections == "auto":
        detections = "bag" if len(has_2d) == V else "blazepose"
    if detections == "bag" and len(has_2d) < V:
        raise MvposeError(f"--detections bag: no /cam_<i>/keypoints_2d_gt topic for cameras "
                          f"{sorted(set(range(V)) - has_2d)} in {[str(b) for b in bags]}")
    missing = sorted(set(range(V)) - set(image_topics))
    if detections == "blazepose" and missing:
        raise MvposeError(f"no image topic /cam_<i>/image_raw or /cam_<i>/sync/image_raw for cameras {missing}")
    J = next(iter(poses.values())).shape[0]
    found: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
    if detections == "bag":
        for key, value in kp2d.items():
            found[key] = (value[:, :2], value[:, 2])
    cached = read_detection_cache(cache) if detections == "blazepose" else {}
    pose_stamps = sorted(poses)
    picks = np.linspace(0, len(pose_stamps) - 1, min(keep_stamps, len(pose_stamps))).astype(int)
    keep = {pose_stamps[i] for i in picks}
    kept: dict[int, dict[int, np.ndarray]] = {}
    detector = None
    try:
        # pass 2: images, one camera's topic at a time (from the first bag that has it)
        for v in sorted(image_topics) if (detections == "blazepose" or keep) else ():
            path, conn = image_topics[v][0]
            reader = _open(path)
            try:
                conn = next(c for c in reader.connections if c.topic == conn.topic)
                for _, _, raw in reader.messages([conn]):
                    msg = ts.deserialize_cdr(raw, conn.msgtype)
                    stamp = _stamp(msg)
                    need = detections == "blazepose" and (stamp, v) not in cached
                    if not need and stamp not in keep:
                        found.setdefault((stamp, v), cached.get((stamp, v), (None, None)))
                        continue
                    image = _image(msg, conn.topic)
                    if stamp in keep:
                        kept.setdefault(stamp, {})[v] = image
                    if need:
                        if detector is None:
                            from mvpose_ros.core.detectors.blazepose import BlazePoseDetector

                            detector = BlazePoseDetector(static_image_mode=True)
                        det = detector.detect(np.ascontiguousarray(image))
                        cached[(stamp, v)] = (det.keypoints, det.confidence)
                    found[(stamp, v)] = cached.get((stamp, v), found.get((stamp, v), (None, None)))
            finally:
                reader.close()
    finally:
        if detector is not None:
            detector.close()
    if detections == "blazepose" and cache is not None:
        write_detection_cache(cache, cached)
    stamps = sorted({s for s, _ in found if all((s, u) in found for u in range(V))})
    points = np.full((len(stamps), V, J, 2), np.nan)
    conf = np.zeros((len(stamps), V, J))
    for f, s in enumerate(stamps):
        for u in range(V):
            uv, c = found[(s, u)]
            if uv is not None and uv.shape[0] == J:
                points[f, u], conf[f, u] = uv, np.nan_to_num(c)
    pose_array = np.stack([poses.get(s, np.full((J, 3), np.nan)) for s in stamps]) if stamps else np.zeros((0, J, 3))
    images = {stamps.index(s): [kept[s].get(u) for u in range(V)] for s in kept if s in stamps}
    return {"rig": rig, "stamps": np.asarray(stamps, dtype=np.int64), "poses": pose_array, "points": points,
            "confidence": conf, "source": detections, "images": images}


def _write_figures(out: Path, evidence: dict) -> list[str]:
    import cv2

    from mvpose_ros.core.safe_load import child_path

    written = []
    rig, poses = evidence["rig"], evidence["poses"]
    for f, images in sorted(evidence["images"].items()):
        projected = rig.project(poses[f])  # (V, J, 2)
        for v, image in enumerate(images):
            if image is None:
                continue
            overlay = draw_overlay(image, projected[v], evidence["points"][f, v])
            scale = min(1.0, _OVERLAY_HEIGHT / overlay.shape[0])
            if scale < 1.0:
                overlay = cv2.resize(overlay, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
            name = child_path(out, f"overlay_f{f:04d}_{rig[v].name}", ".png", "camera name")  # names come from files
            cv2.imwrite(str(name), cv2.cvtColor(overlay, cv2.COLOR_RGB2BGR))
            written.append(name.name)
    if evidence["images"]:
        written.append(_plot_3d(out / "poses_3d.png", poses, sorted(evidence["images"])))
    return written


def _plot_3d(path: Path, poses: np.ndarray, frames: list[int]) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(4 * len(frames), 4))
    for k, f in enumerate(frames):
        ax = fig.add_subplot(1, len(frames), k + 1, projection="3d")
        for parent, child in H36M17.edges:
            seg = poses[f, [parent, child]]
            if np.isfinite(seg).all():
                ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color="C0" if H36M17.joint_names[child][0] == "l" else "C1")
        finite = poses[f][np.isfinite(poses[f]).all(axis=1)]
        if finite.size:
            centre, half = finite.mean(axis=0), max(0.5, float(np.ptp(finite, axis=0).max()) / 2)
            ax.set(xlim=(centre[0] - half, centre[0] + half), ylim=(centre[1] - half, centre[1] + half),
                   zlim=(centre[2] - half, centre[2] + half))
        ax.set_title(f"frame {f}")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path.name


def run(args: argparse.Namespace) -> int:
    """Read the bags, compute the figures, print them (text or JSON) and write the figures."""
    if not 0.0 <= args.min_confidence <= 1.0:
        raise MvposeError(f"--min-confidence must be in [0, 1], got {args.min_confidence}")
    evidence = read_evidence(args.bag, args.input, args.rig, args.detections, args.cache,
                             keep_stamps=_OVERLAY_FRAMES if args.out is not None else 0)
    if evidence["poses"].shape[1] != H36M17.num_joints:
        raise MvposeError(f"bag '{args.bag}' topic {POSE_TOPIC}: poses have {evidence['poses'].shape[1]} joints, "
                          f"expected {H36M17.num_joints} (H36M17)")
    joints = LIMB_JOINTS if args.joints == "limbs" else None
    report = assess(evidence["poses"], evidence["points"], evidence["confidence"], evidence["rig"], joints=joints,
                    min_confidence=args.min_confidence)
    report.update(bag=str(args.bag), detections=evidence["source"], joints=args.joints)
    report = json_ready(report)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        report["figures"] = _write_figures(args.out, evidence)
        (args.out / "quality.json").write_text(json.dumps(report, indent=2) + "\n")
    if args.json:
        print(json.dumps(report))
    else:
        print(f"{report['frames']} frames, {report['views']} views, 2D from {report['detections']}, "
              f"{args.joints} joints")
        def num(key: str) -> str:
            return "n/a" if report[key] is None else f"{report[key]:.1f}"

        print(f"reprojection   median {num('reprojection_px_median')} px (p90 {num('reprojection_px_p90')} px)")
        print(f"bone length    median std {num('bone_length_std_mm_median')} mm")
        print(f"leave-one-out  median {num('loo_px_median')} px")
        print(f"pose rate      {num('pose_rate')}")
    return 0
