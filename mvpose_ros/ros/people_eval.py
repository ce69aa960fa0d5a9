"""Scores of the people graph in ``mvpose run``: ``/humans_3d/poses`` + ``/humans_3d/ids`` against everyone's
ground truth (``/humans_3d/ground_truth``, or ``/human_pose_3d/ground_truth`` as one person).

Messages are kept by stamp and scored in stamp order at the end (``core.evaluation.people_metrics``),
over the sets the graph answered (a dropped set is in the run's ``sets_dropped``, not here).
"""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import PoseArray
from std_msgs.msg import Int32MultiArray

from mvpose_ros.core.evaluation.people_metrics import PeopleScore
from mvpose_ros.core.skeleton import H36M17
from mvpose_ros.ros.markers import pose_array_to_numpy
from mvpose_ros.ros.people_msgs import HUMANS_TOPICS, multiarray_stamp_ns
from mvpose_ros.ros.sync import stamp_ns

__all__ = ["PeopleListener"]
_J = H36M17.num_joints


class PeopleListener:
    """Subscribes (on ``node``) the people outputs and ``gt_topic``; ``summary()`` scores them."""

    def __init__(self, node, gt_topic: str | None, qos, gate_m: float = 0.5) -> None:
        self.gate_m = gate_m
        self.poses: dict[int, np.ndarray] = {}
        self.ids: dict[int, np.ndarray] = {}
        self.truth: dict[int, np.ndarray] = {}
        node.create_subscription(PoseArray, HUMANS_TOPICS["poses"],
                                 lambda m: self.poses.__setitem__(stamp_ns(m), pose_array_to_numpy(m)), qos)
        node.create_subscription(Int32MultiArray, HUMANS_TOPICS["ids"], self._on_ids, qos)
        if gt_topic is not None:
            node.create_subscription(PoseArray, gt_topic,
                                     lambda m: self.truth.__setitem__(stamp_ns(m), pose_array_to_numpy(m)), qos)

    def _on_ids(self, msg: Int32MultiArray) -> None:
        stamp = multiarray_stamp_ns(msg)
        if stamp is not None:
            self.ids[stamp] = np.asarray(msg.data, dtype=int)

    def summary(self) -> dict:
        """``PeopleScore.summary`` over the stamps with poses, ids and ground truth, plus ``people_per_set``."""
        score = PeopleScore(self.gate_m)
        counts = []
        for stamp in sorted(set(self.poses) & set(self.ids)):
            poses, ids = self.poses[stamp].reshape(-1, _J, 3), self.ids[stamp]
            counts.append(len(ids))
            if stamp in self.truth and len(poses) == len(ids):
                score.add(self.truth[stamp].reshape(-1, _J, 3), poses, ids)
        out = score.summary() if self.truth else {}
        out["people_per_set_median"] = float(np.median(counts)) if counts else None
        out["track_ids"] = sorted({int(i) for ids in self.ids.values() for i in ids})
        return out
