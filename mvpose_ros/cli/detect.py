"""`mvpose detect BAG`: BlazePose on a dataset bag's images, optionally 3D poses from them, offline.

    mvpose detect BAG --out DETECTIONS.npz [--poses POSES_BAG] [--method association|triangulation|robust|rpsm]

``--out`` holds the detections in the cache format of ``mvpose quality --cache`` (keys (N, 2) = capture
stamp ns and camera index, points (N, 17, 2) px, confidence (N, 17)); an existing file is reused, so a
second run costs no detector time. ``--poses`` writes a bag with ``/human_pose_3d`` (PoseArray per
frame, world metres, header stamp = capture stamp) and ``/rig/calibration``, the layout ``mvpose
quality`` reads: ``mvpose quality POSES_BAG --input BAG --cache DETECTIONS.npz``.

Methods: ``association`` (default) keeps the views that agree on the person (``core.association``,
per-view median reprojection < 30 px) and triangulates them; ``triangulation`` uses every confident
view (DLT); ``robust`` rejects per joint (``triangulate_robust``); ``rpsm`` renders the detections as
heatmaps (1/10 of the image, sigma 2) and runs the recursive PSM with the default limb priors on the
views association kept.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from mvpose_ros.errors import MvposeError

__all__ = ["register", "run", "detect_bag", "estimate_poses", "write_pose_bag", "METHODS"]

METHODS = ("association", "triangulation", "robust", "rpsm")
_MIN_CONFIDENCE = 0.5
_ASSOC_PX = 30.0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``detect`` subcommand."""
    p = subparsers.add_parser("detect", help="BlazePose 2D detections (and 3D poses) of a dataset bag, offline",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("bag", type=Path, metavar="BAG", help="dataset bag (mvpose layout, e.g. from `convert video`)")
    p.add_argument("--out", type=Path, required=True, help="detections .npz (reused when it exists)")
    p.add_argument("--poses", type=Path, default=None, help="write /human_pose_3d into this new bag")
    p.add_argument("--method", choices=METHODS, default="association")
    p.add_argument("--estimate-offsets", type=int, default=None, metavar="MAX_SHIFT",
                   help="estimate per-camera frame offsets (searching up to MAX_SHIFT frames) for "
                        "`mvpose convert video --offsets` from the detections' multi-view agreement")
    p.add_argument("--json", action="store_true", help="print a one-line JSON summary")
    p.set_defaults(func=run)


def detect_bag(bag: Path, cache: Path) -> tuple[object, np.ndarray, np.ndarray, np.ndarray]:
    """(rig, stamps (F,), points (F, V, 17, 2) px, confidence (F, V, 17)) of every frame of ``bag``.

    Detections already in ``cache`` (same stamp and camera) are reused; the cache is rewritten with all.
    """
    from mvpose_ros.core.detectors.cache import read_detection_cache, write_detection_cache
    from mvpose_ros.io.bag_reader import BagReader

    cached = read_detection_cache(cache)
    detector = None
    stamps = []
    try:
        with BagReader(bag) as reader:
            rig = reader.rig
            for frame in reader.frames():
                stamps.append(frame.stamp_ns)
                for v, image in enumerate(frame.images):
                    if (frame.stamp_ns, v) in cached:
                        continue
                    if detector is None:
                        from mvpose_ros.core.detectors.blazepose import BlazePoseDetector

                        detector = BlazePoseDetector(static_image_mode=True)
                    det = detector.detect(image)
                    cached[(frame.stamp_ns, v)] = (det.keypoints, det.confidence)
    finally:
        if detector is not None:
            detector.close()
    write_detection_cache(cache, cached)
    V = len(rig)
    points = np.stack([[cached[(s, v)][0] for v in range(V)] for s in stamps]) if stamps else np.zeros((0, V, 17, 2))
    conf = np.stack([[cached[(s, v)][1] for v in range(V)] for s in stamps]) if stamps else np.zeros((0, V, 17))
    return rig, np.asarray(stamps, dtype=np.int64), points, conf


def estimate_poses(points: np.ndarray, confidence: np.ndarray, rig, method: str = "association") -> np.ndarray:
    """(F, 17, 3) world metres from (F, V, 17, 2) detections and (F, V, 17) confidences by ``method``."""
    from mvpose_ros.core.evaluation.quality import confident_points
    from mvpose_ros.core.geometry.triangulation import triangulate, triangulate_robust
    from mvpose_ros.core.people.association import associate

    if method not in METHODS:
        raise MvposeError(f"--method must be one of {list(METHODS)}, got '{method}'")
    usable = confident_points(points, confidence, _MIN_CONFIDENCE)
    weights = np.where(np.isfinite(usable[..., 0]), np.nan_to_num(confidence), 0.0)
    if method == "triangulation":
        return triangulate(usable, rig, weights)
    if method == "robust":
        return triangulate_robust(usable, rig, weights)[0]
    keep = np.zeros(points.shape[:2], dtype=bool)  # (F, V): views association keeps
    for f in range(points.shape[0]):  # per frame: 2^V combinations each, tiny
        persons = associate([p[None] for p in usable[f]], [w[None] for w in weights[f]], rig, threshold_px=_ASSOC_PX)
        if persons:
            keep[f, [v for v, i in enumerate(persons[0].views) if i >= 0]] = True
    if method == "association":
        return triangulate(np.where(keep[:, :, None, None], usable, np.nan), rig, weights * keep[:, :, None])
    from mvpose_ros.core.detectors.blazepose import keypoints_to_heatmaps
    from mvpose_ros.core.heatmaps.grid import heatmap_camera
    from mvpose_ros.core.pose3d.limb_priors import LimbPriors
    from mvpose_ros.core.pose3d.pictorial import RpsmConfig, estimate_psm

    grid = (max(2, round(rig[0].width / 10)), max(2, round(rig[0].height / 10)))
    cams = [heatmap_camera(c, *grid) for c in rig]
    maps = np.stack([keypoints_to_heatmaps(points[:, v], weights[:, v], (c.width, c.height), grid, 2.0)
                     for v, c in enumerate(rig)], axis=1)
    maps = np.where(keep[:, :, None, None, None], maps, np.nan)
    return estimate_psm(maps, cams, LimbPriors.default(), RpsmConfig()).joints


def write_pose_bag(path: Path, rig, stamps: np.ndarray, poses: np.ndarray) -> None:
    """A bag with ``/rig/calibration`` and one ``/human_pose_3d`` PoseArray per stamp (NaN joints kept).

    rig None: no rig topic (as a graph recording, whose rig lives in the input bag); frame ``world``.
    """
    from rosbags.rosbag2 import Writer, WriterError

    from mvpose_ros.core.calibration.rig_yaml import rig_yaml_text
    from mvpose_ros.io import bag_schema as schema
    from mvpose_ros.io.bag_writer import pose_array_message

    if path.exists():
        raise MvposeError(f"--poses: '{path}' exists already; choose a new output path")
    ts = schema.typestore()
    T = ts.types
    world = "world" if rig is None else rig.world_frame
    try:
        with Writer(path, version=Writer.VERSION_LATEST) as writer:
            pose_conn = writer.add_connection("/human_pose_3d", schema.POSE_ARRAY_TYPE, typestore=ts)
            if rig is not None:
                rig_conn = writer.add_connection(schema.RIG_TOPIC, schema.STRING_TYPE, typestore=ts,
                                                 offered_qos_profiles=[schema.topic_qos(schema.RIG_TOPIC)])
                first = int(stamps[0]) if len(stamps) else 0
                writer.write(rig_conn, first, ts.serialize_cdr(T[schema.STRING_TYPE](data=rig_yaml_text(rig)),
                                                               schema.STRING_TYPE))
            for stamp, joints in zip(stamps, poses):
                msg = pose_array_message(ts, int(stamp), world, joints)
                writer.write(pose_conn, int(stamp), ts.serialize_cdr(msg, schema.POSE_ARRAY_TYPE))
    except (WriterError, OSError) as exc:
        raise MvposeError(f"cannot write bag '{path}': {exc}") from exc


def run(args: argparse.Namespace) -> int:
    """Detect, optionally estimate and write poses, print a summary."""
    if args.poses is not None and args.poses.exists():
        raise MvposeError(f"--poses: '{args.poses}' exists already; choose a new output path")
    rig, stamps, points, conf = detect_bag(args.bag, args.out)
    summary = {"frames": int(len(stamps)), "views": len(rig), "detections": str(args.out),
               "detection_rate": float(np.mean(conf >= _MIN_CONFIDENCE)) if conf.size else 0.0}
    if args.poses is not None:
        poses = estimate_poses(points, conf, rig, args.method)
        write_pose_bag(args.poses, rig, stamps, poses)
        summary.update(poses=str(args.poses), method=args.method,
                       pose_rate=float(np.mean(np.isfinite(poses).all(-1).any(-1))) if len(poses) else 0.0)
    if args.estimate_offsets is not None:
        from mvpose_ros.core.timing.time_offsets import estimate_frame_offsets

        usable = np.where(conf >= _MIN_CONFIDENCE, conf, 0.0)
        estimate = estimate_frame_offsets(points, usable, rig, max_shift=args.estimate_offsets)
        summary.update(offsets=",".join(str(o) for o in estimate.offsets),
                       offsets_reprojection_px=round(estimate.reprojection_px, 2),
                       unshifted_reprojection_px=round(estimate.reprojection_px_unshifted, 2))
    print(json.dumps(summary) if args.json else "  ".join(f"{k}: {v}" for k, v in summary.items()))
    return 0
