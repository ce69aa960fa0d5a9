"""The 2D evidence of recorded 3D poses, read from bags: poses, 2D points per view, the rig and a few images.

The recorded bag holds ``/human_pose_3d`` (PoseArray, world metres, header stamp = capture stamp). Images,
2D topics and the rig come from the recorded bag or from the dataset bag that was played: images are
``/cam_<i>/image_raw`` or, in a graph recording made with ``--record-images``, ``/cam_<i>/sync/image_raw``,
each raw or ``/compressed`` (JPEG/PNG), matched to poses by header stamp. A recording keeps the latched
``/rig/calibration`` and the played 2D topics, so it is enough alone for synthetic bags.
The 2D evidence (``detections``):

``auto``       ``/cam_<i>/keypoints_2d_gt`` when every camera has it (synthetic bags), else BlazePose;
``bag``        those 2D topics (visibility = confidence);
``blazepose``  MediaPipe BlazePose run on the images (static image mode), cached in ``cache`` (.npz).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import yaml

from mvpose_ros.core.detectors.cache import read_detection_cache, write_detection_cache
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.detections import LazyDetector
from mvpose_ros.io.image_codec import decode_compressed

__all__ = ["POSE_TOPIC", "OVERLAY_FRAMES", "open_bag", "load_rig_from_bags", "read_images", "read_evidence"]

POSE_TOPIC = "/human_pose_3d"
#: Frames whose images ``read_evidence`` keeps by default (for overlays).
OVERLAY_FRAMES = 3
_IMAGE = re.compile(r"^/cam_(\d+)/(sync/)?image_raw(/compressed)?$")
_KP2D = re.compile(r"^/cam_(\d+)/keypoints_2d_gt$")


def open_bag(path: Path):
    """A rosbags Reader open on ``path``; MvposeError naming the bag when it is missing or unreadable."""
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
    if hasattr(msg, "format"):  # CompressedImage
        return decode_compressed(np.asarray(msg.data, dtype=np.uint8), msg.format, f"topic {topic}")
    if msg.encoding not in ("rgb8", "bgr8"):
        raise MvposeError(f"topic {topic}: image encoding '{msg.encoding}' is not rgb8 or bgr8")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    image = np.asarray(msg.data, dtype=np.uint8).reshape(h, step)[:, : 3 * w].reshape(h, w, 3)
    return image[..., ::-1] if msg.encoding == "bgr8" else image


def load_rig_from_bags(bags: list[Path], rig_path: Path | None):
    """The rig of ``rig_path``, else the first of ``bags`` holding a latched /rig/calibration."""
    from mvpose_ros.core.calibration import load_rig
    from mvpose_ros.core.calibration.rig_yaml import rig_from_dict
    from mvpose_ros.io.bag_schema import RIG_TOPIC, STRING_TYPE, typestore

    if rig_path is not None:
        return load_rig(rig_path)
    for path in bags:
        reader = open_bag(path)
        try:
            conns = [c for c in reader.connections if c.topic == RIG_TOPIC]
            for _, _, raw in reader.messages(conns) if conns else ():  # rosbags reads every topic for []
                text = typestore().deserialize_cdr(raw, STRING_TYPE).data
                return rig_from_dict(yaml.safe_load(text), f"bag '{path}' topic {RIG_TOPIC}")
        finally:
            reader.close()
    raise MvposeError(f"no bag of {[str(b) for b in bags]} holds {RIG_TOPIC}; pass the calibration with --rig")


def _small_messages(bags: list[Path], V: int, ts) -> tuple[dict, dict, dict]:
    """Pass 1, everything but images: (poses {stamp: (J, 3)}, 2D topics {(stamp, view): (J, 3)},
    image topics {view: [(bag, connection), ...]}).
    """
    poses: dict[int, np.ndarray] = {}
    kp2d: dict[tuple[int, int], np.ndarray] = {}
    image_topics: dict[int, list[tuple[Path, object]]] = {}
    for path in bags:
        reader = open_bag(path)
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
    return poses, kp2d, image_topics


def _evidence_source(detections: str, kp2d: dict, image_topics: dict, V: int, bags: list[Path]) -> str:
    """'bag' or 'blazepose' for ``detections`` ('auto' picks); MvposeError when the bags lack what it needs."""
    has_2d = {v for _, v in kp2d}
    if detections == "auto":
        detections = "bag" if len(has_2d) == V else "blazepose"
    if detections == "bag" and len(has_2d) < V:
        raise MvposeError(f"--detections bag: no /cam_<i>/keypoints_2d_gt topic for cameras "
                          f"{sorted(set(range(V)) - has_2d)} in {[str(b) for b in bags]}")
    missing = sorted(set(range(V)) - set(image_topics))
    if detections == "blazepose" and missing:
        raise MvposeError(f"no image topic /cam_<i>/image_raw or /cam_<i>/sync/image_raw (raw or /compressed) for "
                          f"cameras {missing} in {[str(b) for b in bags]}: record with --record-images or pass "
                          f"the played bag with --input")
    return detections


def _image_pass(image_topics: dict, ts, detect_all: bool, cached: dict, keep: set[int], found: dict) -> dict:
    """Pass 2, one camera's image topic at a time (from the first bag that has it): detect what ``cached`` lacks
    (``detect_all``), fill ``found`` {(stamp, view): (uv, confidence)}; the images of the ``keep`` stamps.
    """
    kept: dict[int, dict[int, np.ndarray]] = {}
    with LazyDetector() as detect:
        for v in sorted(image_topics) if (detect_all or keep) else ():
            path, conn = image_topics[v][0]
            reader = open_bag(path)
            try:
                conn = next(c for c in reader.connections if c.topic == conn.topic)
                for _, _, raw in reader.messages([conn]):
                    msg = ts.deserialize_cdr(raw, conn.msgtype)
                    stamp = _stamp(msg)
                    need = detect_all and (stamp, v) not in cached
                    if not need and stamp not in keep:
                        found.setdefault((stamp, v), cached.get((stamp, v), (None, None)))
                        continue
                    image = _image(msg, conn.topic)
                    if stamp in keep:
                        kept.setdefault(stamp, {})[v] = image
                    if need:
                        cached[(stamp, v)] = detect(np.ascontiguousarray(image))
                    found[(stamp, v)] = cached.get((stamp, v), found.get((stamp, v), (None, None)))
            finally:
                reader.close()
    return kept


def _frame_arrays(found: dict, poses: dict, kept: dict, V: int, J: int) -> dict:
    """The stamps every view has evidence for, with their poses, points, confidences and kept images."""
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
    return {"stamps": np.asarray(stamps, dtype=np.int64), "poses": pose_array, "points": points,
            "confidence": conf, "images": images}


def read_images(bags: list[Path], V: int, stamps: set[int]) -> dict[int, dict[int, np.ndarray]]:
    """The RGB images {stamp: {view: (H, W, 3)}} of ``stamps``, each camera from the first bag with its images."""
    from mvpose_ros.io.bag_schema import typestore

    ts = typestore()
    _, _, image_topics = _small_messages(bags, V, ts)
    return _image_pass(image_topics, ts, False, {}, set(stamps), {})


def read_evidence(bag: Path, input_bag: Path | None, rig_path: Path | None, detections: str = "auto",
                  cache: Path | None = None, keep_stamps: int = OVERLAY_FRAMES) -> dict:
    """Poses, 2D evidence, rig and a few images from the bags (see the module docstring).

    Returns {rig, stamps (F,), poses (F, J, 3), points (F, V, J, 2), confidence (F, V, J), source,
    images {frame index: [V RGB images]}}. Frames are the stamps at which every camera has an image (or
    2D topic); a pose of another stamp is ignored. Raises MvposeError naming the bag or topic.
    """
    from mvpose_ros.io.bag_schema import typestore

    bags = [bag] + ([input_bag] if input_bag is not None else [])
    rig = load_rig_from_bags(bags, rig_path)
    V = len(rig)
    ts = typestore()
    poses, kp2d, image_topics = _small_messages(bags, V, ts)
    if not poses:
        raise MvposeError(f"bag '{bag}' has no messages on {POSE_TOPIC}")
    source = _evidence_source(detections, kp2d, image_topics, V, bags)
    found = {key: (value[:, :2], value[:, 2]) for key, value in kp2d.items()} if source == "bag" else {}
    cached = read_detection_cache(cache) if source == "blazepose" else {}
    pose_stamps = sorted(poses)
    picks = np.linspace(0, len(pose_stamps) - 1, min(keep_stamps, len(pose_stamps))).astype(int)
    keep = {pose_stamps[i] for i in picks}
    kept = _image_pass(image_topics, ts, source == "blazepose", cached, keep, found)
    if source == "blazepose" and cache is not None:
        write_detection_cache(cache, cached)
    J = next(iter(poses.values())).shape[0]
    return {"rig": rig, **_frame_arrays(found, poses, kept, V, J), "source": source}
