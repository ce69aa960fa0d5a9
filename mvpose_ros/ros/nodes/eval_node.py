"""eval_node: MPJPE of /human_pose_3d against /human_pose_3d/ground_truth, matched by exact stamp.

The action of a frame is the ``action`` field of the latest ``/dataset/metadata`` JSON when its ground
truth arrived (frames before the first metadata take its action; 'unknown' if none ever comes). At
shutdown (``destroy_node``) ``eval.json`` and ``eval.md`` are
written to ``output_dir`` (``eval_report``); ``eval/status`` (latched JSON) carries the running MPJPE.
Unmatched poses or ground truths older than the newest match are counted, not evaluated.
"""

from __future__ import annotations

import json
import sys

import numpy as np
from geometry_msgs.msg import PoseArray
from std_msgs.msg import String

from mvpose_ros.core.evaluation.metrics import mpjpe
from mvpose_ros.ros.eval_report import evaluation_report, write_report
from mvpose_ros.ros.graph_params import EVAL_PARAMS
from mvpose_ros.ros.markers import pose_array_to_numpy
from mvpose_ros.ros.node_shell import GraphNode, spin_main
from mvpose_ros.ros.qos import output_qos, status_qos
from mvpose_ros.ros.stamp_sets import StampPairs
from mvpose_ros.ros.sync import stamp_ns

__all__ = ["EvalNode", "main"]

#: Poses (or ground truths) kept per side while waiting for their partner; beyond it the oldest is unmatched.
MAX_WAITING = 1000


class EvalNode(GraphNode):
    """Collects matched (pose, ground truth, action) triples; ``report()`` evaluates them."""

    def __init__(self, **kwargs) -> None:
        super().__init__("eval_node", EVAL_PARAMS, **kwargs)
        self.pairs = StampPairs(("pose", "gt"), MAX_WAITING)
        self.matched: list[tuple[int, np.ndarray, np.ndarray, str]] = []
        self.action: str | None = None  # None until the first /dataset/metadata
        self.create_subscription(PoseArray, self.p["pose_topic"], lambda m: self._on_pose("pose", m), output_qos(50))
        self.create_subscription(PoseArray, self.p["ground_truth_topic"], lambda m: self._on_pose("gt", m),
                                 output_qos(50))
        self.create_subscription(String, self.p["metadata_topic"], self._on_metadata, output_qos(10))
        self.status_pub = self.create_publisher(String, "eval/status", status_qos())
        self.create_timer(self.p["status_period"], self.publish_status)

    def _on_metadata(self, msg: String) -> None:
        try:
            self.action = str(json.loads(msg.data).get("action", self.action))
        except (json.JSONDecodeError, AttributeError) as exc:
            return self.get_logger().warning(f"{self.p['metadata_topic']}: not a JSON object ({exc})")
        # frames that came before any metadata (another topic, so it may overtake) take the first action
        self.matched = [(s, p, g, self.action if a is None else a) for s, p, g, a in self.matched]
        self.waiting["gt"] = {s: (g, self.action if a is None else a) for s, (g, a) in self.waiting["gt"].items()}

    @property
    def waiting(self) -> dict[str, dict]:
        """Poses and ground truths waiting for their partner, by side then stamp."""
        return self.pairs.waiting

    @property
    def unmatched(self) -> dict[str, int]:
        return self.pairs.unmatched

    def _on_pose(self, kind: str, msg: PoseArray) -> None:
        stamp = stamp_ns(msg)
        value = (pose_array_to_numpy(msg), self.action) if kind == "gt" else pose_array_to_numpy(msg)
        pair = self.pairs.add(kind, stamp, value)
        if pair is not None:
            pose, (gt, action) = pair
            self.matched.append((stamp, pose, gt, action))

    def report(self) -> dict:
        """The evaluation of every match so far (``eval_report.evaluation_report``)."""
        shapes_ok = [m for m in self.matched if m[1].shape == m[2].shape == (17, 3)]
        pred = np.array([m[1] for m in shapes_ok]).reshape(-1, 17, 3)
        gt = np.array([m[2] for m in shapes_ok]).reshape(-1, 17, 3)
        return evaluation_report(pred, gt, [m[3] or "unknown" for m in shapes_ok], self.unmatched)

    def publish_status(self) -> None:
        last = [mpjpe(m[1], m[2]) * 1000 for m in self.matched[-50:] if m[1].shape == m[2].shape]
        status = {"frames": len(self.matched), "unmatched": self.unmatched,
                  "recent_mpjpe_mm": float(np.nanmean(last)) if last and np.isfinite(last).any() else None}
        self.status_pub.publish(String(data=json.dumps(status)))

    def destroy_node(self) -> None:
        if getattr(self, "matched", None) is not None and self.p["output_dir"]:
            paths = write_report(self.report(), self.p["output_dir"])
            self.get_logger().info(f"wrote {', '.join(map(str, paths))}")
        super().destroy_node()


def main(args=None) -> int:
    """Run eval_node until Ctrl-C or shutdown (then write the report); 2 on a parameter error."""
    return spin_main(EvalNode, args, "eval_node")


if __name__ == "__main__":
    sys.exit(main())
