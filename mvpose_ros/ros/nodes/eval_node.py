"""eval_node: MPJPE of /human_pose_3d against /human_pose_3d/ground_truth at each pose's stamp (interpolated).

The action of a frame is the ``action`` field of the latest ``/dataset/metadata`` JSON when its ground
truth arrived (frames before the first metadata take its action; 'unknown' if none ever comes). At
shutdown (``destroy_node``) ``eval.json`` and ``eval.md`` are
written to ``output_dir`` (``eval_report``); ``eval/status`` (latched JSON) carries the running MPJPE.
Unmatched poses or ground truths older than the newest match are counted, not evaluated.
"""

from __future__ import annotations

import json
import sys

from geometry_msgs.msg import PoseArray
from std_msgs.msg import String

from mvpose_ros.ros.eval_report import PoseMatches, write_report
from mvpose_ros.ros.graph_params import EVAL_PARAMS
from mvpose_ros.ros.markers import pose_array_to_numpy
from mvpose_ros.ros.node_shell import GraphNode, spin_main
from mvpose_ros.ros.qos import output_qos, status_qos
from mvpose_ros.ros.sync import stamp_ns

__all__ = ["EvalNode", "main"]

#: Poses (or ground truths) kept per side while waiting for their partner; beyond it the oldest is unmatched.
MAX_WAITING = 1000


class EvalNode(GraphNode):
    """Collects matched (pose, ground truth, action) triples (``PoseMatches``); ``report()`` evaluates them."""

    def __init__(self, **kwargs) -> None:
        super().__init__("eval_node", EVAL_PARAMS, **kwargs)
        self.matches = PoseMatches(MAX_WAITING)
        self.create_subscription(PoseArray, self.p["pose_topic"], lambda m: self._on_pose("pose", m), output_qos(50))
        self.create_subscription(PoseArray, self.p["ground_truth_topic"], lambda m: self._on_pose("gt", m),
                                 output_qos(50))
        self.create_subscription(String, self.p["metadata_topic"], self._on_metadata, output_qos(10))
        self.status_pub = self.create_publisher(String, "eval/status", status_qos())
        self.create_timer(self.p["status_period"], self.publish_status)

    def _on_metadata(self, msg: String) -> None:
        try:
            action = str(json.loads(msg.data).get("action", self.matches.action))
        except (json.JSONDecodeError, AttributeError) as exc:
            return self.get_logger().warning(f"{self.p['metadata_topic']}: not a JSON object ({exc})")
        self.matches.set_action(action)

    def _on_pose(self, side: str, msg: PoseArray) -> None:
        self.matches.add(side, stamp_ns(msg), pose_array_to_numpy(msg))

    @property
    def waiting(self) -> dict[str, dict]:
        """Poses and ground truths waiting for their partner, by side then stamp."""
        return self.matches.pairs.waiting

    @property
    def unmatched(self) -> dict[str, int]:
        return self.matches.pairs.unmatched

    def report(self) -> dict:
        """The evaluation at the end of the streams (``eval_report.evaluation_report``): the poses after the
        last ground truth by up to half its interval are matched by extrapolation first.
        """
        self.matches.finish()
        return self.matches.report()

    def publish_status(self) -> None:
        status = {"frames": len(self.matches.matched), "unmatched": self.unmatched,
                  "recent_mpjpe_mm": self.matches.recent_mpjpe_mm()}
        self.status_pub.publish(String(data=json.dumps(status)))
        self.diagnostics.update(status)

    def destroy_node(self) -> None:
        if getattr(self, "matches", None) is not None and self.p["output_dir"]:
            paths = write_report(self.report(), self.p["output_dir"])
            self.get_logger().info(f"wrote {', '.join(map(str, paths))}")
        super().destroy_node()


def main(args=None) -> int:
    """Run eval_node until Ctrl-C or shutdown (then write the report); 2 on a parameter error."""
    return spin_main(EvalNode, args, "eval_node")


if __name__ == "__main__":
    sys.exit(main())
