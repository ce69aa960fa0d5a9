"""The people graph's outputs and 2D people, read from a recording (``mvpose run --record``).

Per set the recording holds ``/humans_3d/poses`` (PoseArray, world metres, J joints per person),
``/humans_3d/ids`` (Int32MultiArray, one id per block; its stamp in ``layout.dim[*].label`` =
'stamp_ns=<ns>'), per camera ``/cam_<i>/people_2d`` (PoseArray of (u px, v px, confidence) per joint, J
per person, in no order): the 2D people the association was given, and ``/humans_3d/detections``
(Int32MultiArray, people x cameras: the block of each camera's ``people_2d`` each person took, -1 none;
the columns' cameras in ``layout.dim[1].label`` = 'cameras=<cam>,...'), which recordings made before
people_node published it lack (``core.evaluation.people_quality`` then matches by reprojection).

Runs: each topic's stamps are read in recorded order; a stamp before the previous one of the same topic
(a looping bag, a restarted source: people_node then starts its tracker afresh) begins a new run, so the
sets of a recording are (run, stamp) pairs and the same stamp of two loops stays two sets.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from mvpose_ros.errors import MvposeError
from mvpose_ros.io.evidence import POSE_TOPIC, open_bag

__all__ = ["PEOPLE_POSES_TOPIC", "PEOPLE_IDS_TOPIC", "PEOPLE_DETECTIONS_TOPIC", "CAMERAS_LABEL", "read_detections",
           "read_people_evidence"]

PEOPLE_POSES_TOPIC = "/humans_3d/poses"
PEOPLE_IDS_TOPIC = "/humans_3d/ids"
PEOPLE_DETECTIONS_TOPIC = "/humans_3d/detections"
#: Label prefix of ``/humans_3d/detections``' camera dimension: 'cameras=cam_0,cam_1,...'.
CAMERAS_LABEL = "cameras="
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


def read_detections(msg: object, topic: str) -> tuple[int, list[str], np.ndarray]:
    """(stamp ns, the columns' camera names, (P, C) detection index per person and camera) of a
    ``/humans_3d/detections`` message; MvposeError naming ``topic`` for a layout that does not say them.
    """
    stamp = _ids_stamp(msg, topic)
    dims = list(msg.layout.dim)
    if len(dims) < 2 or not dims[1].label.startswith(CAMERAS_LABEL):
        raise MvposeError(f"topic {topic} at stamp {stamp} ns: layout.dim[1] is not '{CAMERAS_LABEL}<cam>,...'")
    names = dims[1].label[len(CAMERAS_LABEL):]
    cameras = names.split(",") if names else []
    data = np.asarray(msg.data, dtype=int)
    if len(cameras) == 0 and len(data) or len(cameras) and len(data) % len(cameras):
        raise MvposeError(f"topic {topic} at stamp {stamp} ns: {len(data)} entries for {len(cameras)} cameras")
    return stamp, cameras, data.reshape(-1, max(len(cameras), 1))[:, :len(cameras)]


def _view_columns(cameras: list[str], V: int) -> list[tuple[int, int]]:
    """(column, view) of the ``cameras`` of a detections message that are ``cam_<i>`` with i < V."""
    out = []
    for c, name in enumerate(cameras):
        m = _PEOPLE_2D.match(f"/{name.lstrip('/')}/people_2d")
        if m and int(m.group(1)) < V:
            out.append((c, int(m.group(1))))
    return out


class _Runs:
    """Per topic, the run of each message: a stamp before the topic's previous one starts the next run."""

    def __init__(self) -> None:
        self.last: dict[str, int] = {}
        self.run: dict[str, int] = {}

    def __call__(self, topic: str, stamp: int) -> int:
        if stamp < self.last.get(topic, stamp):
            self.run[topic] = self.run.get(topic, 0) + 1
        self.last[topic] = stamp
        return self.run.get(topic, 0)


def _view_people(values: np.ndarray, topic: str, stamp: int) -> tuple[np.ndarray, np.ndarray]:
    """(D, J, 3) (u, v, confidence) -> ((D, J, 2) px, NaN missed; (D, J) confidence, 0 missed)."""
    conf = values[..., 2]
    if not (np.isfinite(conf) & (conf >= 0.0) & (conf <= 1.0)).all():
        raise MvposeError(f"topic {topic} at stamp {stamp} ns: a joint confidence (z) is not in [0, 1]")
    points = values[..., :2].copy()
    missed = ~np.isfinite(points).all(axis=-1) | (conf <= 0.0)
    points[missed] = np.nan
    return points, np.where(missed, 0.0, conf)


def _check_taken(taken: np.ndarray, people: int, views: list, stamp: int) -> None:
    """MvposeError naming the topic and stamp for a recorded association that does not fit the set's messages."""
    where = f"topic {PEOPLE_DETECTIONS_TOPIC} at stamp {stamp} ns"
    if len(taken) != people:
        raise MvposeError(f"{where}: {len(taken)} people for {people} ids on {PEOPLE_IDS_TOPIC}")
    for v, view in enumerate(views):
        count = 0 if view is None else len(view[0])
        bad = (taken[:, v] < -1) | ((taken[:, v] >= count) & (view is not None))
        if bad.any():
            raise MvposeError(f"{where}: a person took block {int(taken[bad, v][0])} of /cam_{v}/people_2d, which "
                              f"holds {count} people")


def read_people_evidence(bag: Path, V: int, J: int) -> dict:
    """The people of ``bag`` (see the module docstring) for a rig of ``V`` views and ``J``-joint skeletons.

    Returns {runs (F,) and stamps (F,) of the sets with both poses and ids (in run, then stamp order), ids
    [(P_f,)], poses [(P_f, J, 3)], people_2d [[((D, J, 2), (D, J)) or None per view]], taken [(P_f, V) or
    None where the set's association is not recorded], views_2d (the cameras with people_2d messages),
    sets_without_ids, missing, single_runs / single_stamps / single_poses (S, J, 3) / single_people_2d:
    ``/human_pose_3d`` (the longest-tracked person) and each of its sets' 2D people}: ``missing`` names what
    the bag lacks for a per-person assessment (None when nothing). Raises MvposeError naming the topic for
    malformed messages (poses not whole people, ids or detections of another count).
    """
    from mvpose_ros.io.bag_schema import typestore

    ts = typestore()
    poses: dict[tuple[int, int], np.ndarray] = {}
    ids: dict[tuple[int, int], np.ndarray] = {}
    taken: dict[tuple[int, int], np.ndarray] = {}
    people_2d: dict[tuple[int, int, int], tuple[np.ndarray, np.ndarray]] = {}
    single: dict[tuple[int, int], np.ndarray] = {}
    runs = _Runs()
    topics = (PEOPLE_POSES_TOPIC, PEOPLE_IDS_TOPIC, PEOPLE_DETECTIONS_TOPIC, POSE_TOPIC)
    reader = open_bag(bag)
    try:
        conns = [c for c in reader.connections if c.topic in topics
                 or ((m := _PEOPLE_2D.match(c.topic)) and int(m.group(1)) < V)]
        for conn, _, raw in reader.messages(conns) if conns else ():
            msg = ts.deserialize_cdr(raw, conn.msgtype)
            if conn.topic == PEOPLE_IDS_TOPIC:
                stamp = _ids_stamp(msg, conn.topic)
                ids[(runs(conn.topic, stamp), stamp)] = np.asarray(msg.data, dtype=int)
            elif conn.topic == PEOPLE_DETECTIONS_TOPIC:
                stamp, cameras, index = read_detections(msg, conn.topic)
                full = np.full((len(index), V), -1, dtype=int)
                for c, v in _view_columns(cameras, V):
                    full[:, v] = index[:, c]
                taken[(runs(conn.topic, stamp), stamp)] = full
            else:
                key = (runs(conn.topic, _stamp(msg)), _stamp(msg))
                if conn.topic == POSE_TOPIC:
                    single[key] = _one_pose(msg, conn.topic, J)
                elif conn.topic == PEOPLE_POSES_TOPIC:
                    poses[key] = _blocks(msg, conn.topic, J)
                else:
                    people_2d[key + (int(_PEOPLE_2D.match(conn.topic).group(1)),)] = _view_people(
                        _blocks(msg, conn.topic, J), conn.topic, key[1])
    finally:
        reader.close()
    views_2d = sorted({v for _, _, v in people_2d})  # a recording has every output topic, with or without messages
    missing = None
    if not poses:
        missing = f"no messages on {PEOPLE_POSES_TOPIC}: not a recording of the people graph"
    elif not ids:
        missing = f"no messages on {PEOPLE_IDS_TOPIC}: the people's track ids are not recorded"
    elif not views_2d:
        missing = ("no /cam_<i>/people_2d topic: the 2D people the association used are not recorded, so no "
                   "person can be judged against their own detections")
    sets = sorted(set(poses) & set(ids))
    for key in sets:
        if len(ids[key]) != len(poses[key]):
            raise MvposeError(f"topic {PEOPLE_IDS_TOPIC} at stamp {key[1]} ns: {len(ids[key])} ids for "
                              f"{len(poses[key])} people on {PEOPLE_POSES_TOPIC}")
        if key in taken:
            _check_taken(taken[key], len(ids[key]), [people_2d.get(key + (v,)) for v in range(V)], key[1])
    ones = sorted(single)
    return {"runs": np.asarray([r for r, _ in sets], dtype=int),
            "stamps": np.asarray([s for _, s in sets], dtype=np.int64),
            "ids": [ids[k] for k in sets], "poses": [poses[k] for k in sets], "taken": [taken.get(k) for k in sets],
            "people_2d": [[people_2d.get(k + (v,)) for v in range(V)] for k in sets],
            "views_2d": views_2d, "sets_without_ids": len(set(poses) - set(ids)), "missing": missing,
            "single_runs": np.asarray([r for r, _ in ones], dtype=int),
            "single_stamps": np.asarray([s for _, s in ones], dtype=np.int64),
            "single_poses": np.stack([single[k] for k in ones]) if ones else np.zeros((0, J, 3)),
            "single_people_2d": [[people_2d.get(k + (v,)) for v in range(V)] for k in ones]}
