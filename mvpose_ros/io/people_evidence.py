"""The people graph's outputs and 2D people, read from a recording (``mvpose run --record``).

Per set the recording holds ``/humans_3d/poses`` (PoseArray, world metres, J joints per person),
``/humans_3d/ids`` (Int32MultiArray, one id per block; its stamp in ``layout.dim[*].label`` =
'stamp_ns=<ns>') and, per camera, ``/cam_<i>/people_2d`` (PoseArray of (u px, v px, confidence) per
joint, J per person, in no order): the 2D people the association was given. Which detection went to
which person is not recorded (``core.evaluation.people_quality`` recovers it).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from mvpose_ros.errors import MvposeError
from mvpose_ros.io.evidence import POSE_TOPIC, open_bag

__all__ = ["PEOPLE_POSES_TOPIC", "PEOPLE_IDS_TOPIC", "read_people_evidence"]

PEOPLE_POSES_TOPIC = "/humans_3d/poses"
PEOPLE_IDS_TOPIC = "/humans_3d/ids"
_PEOPLE_2D = re.compile(r"^/cam_(\d+)/people_2d$")
_STAMP_LABEL = "stamp_ns="


def _stamp(msg: object) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _blocks(msg: object, topic: str, J: int) -> np.ndarray:
    """(P, J, 3) of a PoseArray of J-pose blocks; MvposeError naming ``topic`` and the stamp otherwise."""
    values = np.array([(p.position.x, p.position.y, p.position.z) for p in msg.poses], dtype=np.float64)
    if len(values) % J:
        raise MvposeError(f"topic {topic} at stamp {_stamp(msg)} ns: {len(values)} poses is not a whole number "
                          f"of {J}-joint people")
    return values.reshape(-1, J, 3)


def _one_pose(msg: object, topic: str, J: int) -> np.ndarray:
    """(J, 3) of a one-person PoseArray (none: J NaN joints)."""
    blocks = _blocks(msg, topic, J)
    if len(blocks) > 1:
        raise MvposeError(f"topic {topic} at stamp {_stamp(msg)} ns: {len(msg.poses)} poses, expected {J} (H36M17)")
    return blocks[0] if len(blocks) else np.full((J, 3), np.nan)


def _ids_stamp(msg: object, topic: str) -> int:
    for dim in msg.layout.dim:
        if dim.label.startswith(_STAMP_LABEL):
            try:
                return int(dim.label[len(_STAMP_LABEL):])
            except ValueError:
                break
    raise MvposeError(f"topic {topic}: a message without a '{_STAMP_LABEL}<ns>' layout label (its stamp)")


def _view_people(values: np.ndarray, topic: str, stamp: int) -> tuple[np.ndarray, np.ndarray]:
    """(D, J, 3) (u, v, confidence) -> ((D, J, 2) px, NaN missed; (D, J) confidence, 0 missed)."""
    conf = values[..., 2]
    if not (np.isfinite(conf) & (conf >= 0.0) & (conf <= 1.0)).all():
        raise MvposeError(f"topic {topic} at stamp {stamp} ns: a joint confidence (z) is not in [0, 1]")
    points = values[..., :2].copy()
    missed = ~np.isfinite(points).all(axis=-1) | (conf <= 0.0)
    points[missed] = np.nan
    return points, np.where(missed, 0.0, conf)


def read_people_evidence(bag: Path, V: int, J: int) -> dict:
    """The people of ``bag`` (see the module docstring) for a rig of ``V`` views and ``J``-joint skeletons.

    Returns {stamps (F,) of the sets with both poses and ids, ids [(P_f,)], poses [(P_f, J, 3)], people_2d
    [[((D, J, 2), (D, J)) or None per view]], views_2d (the cameras with people_2d messages), sets_without_ids,
    missing, single_stamps / single_poses (S, J, 3) / single_people_2d: ``/human_pose_3d`` (the longest-tracked
    person) and each of its stamps' 2D people}: ``missing`` names what the bag lacks for a per-person
    assessment (None when nothing). Raises
    MvposeError naming the topic for malformed messages (poses not whole people, ids of another count).
    """
    from mvpose_ros.io.bag_schema import typestore

    ts = typestore()
    poses: dict[int, np.ndarray] = {}
    ids: dict[int, np.ndarray] = {}
    people_2d: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
    single: dict[int, np.ndarray] = {}
    reader = open_bag(bag)
    try:
        conns = [c for c in reader.connections if c.topic in (PEOPLE_POSES_TOPIC, PEOPLE_IDS_TOPIC, POSE_TOPIC)
                 or ((m := _PEOPLE_2D.match(c.topic)) and int(m.group(1)) < V)]
        for conn, _, raw in reader.messages(conns) if conns else ():
            msg = ts.deserialize_cdr(raw, conn.msgtype)
            if conn.topic == POSE_TOPIC:
                single[_stamp(msg)] = _one_pose(msg, conn.topic, J)
            elif conn.topic == PEOPLE_POSES_TOPIC:
                poses[_stamp(msg)] = _blocks(msg, conn.topic, J)
            elif conn.topic == PEOPLE_IDS_TOPIC:
                ids[_ids_stamp(msg, conn.topic)] = np.asarray(msg.data, dtype=int)
            else:
                stamp = _stamp(msg)
                people_2d[(stamp, int(_PEOPLE_2D.match(conn.topic).group(1)))] = _view_people(
                    _blocks(msg, conn.topic, J), conn.topic, stamp)
    finally:
        reader.close()
    views_2d = sorted({v for _, v in people_2d})  # a recording has every output topic, with or without messages
    missing = None
    if not poses:
        missing = f"no messages on {PEOPLE_POSES_TOPIC}: not a recording of the people graph"
    elif not ids:
        missing = f"no messages on {PEOPLE_IDS_TOPIC}: the people's track ids are not recorded"
    elif not views_2d:
        missing = ("no /cam_<i>/people_2d topic: the 2D people the association used are not recorded, so no "
                   "person can be judged against their own detections")
    stamps = sorted(set(poses) & set(ids))
    for s in stamps:
        if len(ids[s]) != len(poses[s]):
            raise MvposeError(f"topic {PEOPLE_IDS_TOPIC} at stamp {s} ns: {len(ids[s])} ids for "
                              f"{len(poses[s])} people on {PEOPLE_POSES_TOPIC}")
    return {"stamps": np.asarray(stamps, dtype=np.int64), "ids": [ids[s] for s in stamps],
            "poses": [poses[s] for s in stamps],
            "people_2d": [[people_2d.get((s, v)) for v in range(V)] for s in stamps],
            "views_2d": views_2d, "sets_without_ids": len(set(poses) - set(ids)), "missing": missing,
            "single_stamps": np.asarray(sorted(single), dtype=np.int64),
            "single_poses": np.stack([single[s] for s in sorted(single)]) if single else np.zeros((0, J, 3)),
            "single_people_2d": [[people_2d.get((s, v)) for v in range(V)] for s in sorted(single)]}
