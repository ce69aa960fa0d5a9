"""people_node: the people graph's 3D stage. Every camera's 2D people of a set -> tracked 3D people.

Subscribes per camera ``<cam>/people_2d`` + ``<cam>/people_2d/camera_info`` (same stamp) and
``people_2d/sets`` (the reports of several 2D nodes, each serving a camera subset, are merged per set:
``ros.people_reports``); world poses from ``rig_file`` or ``/rig/calibration``. Per set
``core.people.estimator.PeopleEstimator`` associates the views' people, estimates each person's 3D
pose (``method``), tracks ids and filters over time (``people_tracker.*`` / ``people_filter.*``).
Publishes the confirmed people on ``/humans_3d/poses``, ``/humans_3d/ids``, ``/humans_3d/std`` and
``/humans_3d/markers``, and which camera's 2D person each of them took on ``/humans_3d/detections`` (the
association, so ``mvpose quality`` judges each person against exactly their detections; layouts:
``ros.people_msgs``), and the longest-tracked person on
``/human_pose_3d`` (+ markers, confidence) as rpsm_node does; with nobody tracked ``/human_pose_3d``
carries J NaN joints (nothing placed), so every set is answered. Latched ``/humans_3d/status``.
A stamp before the previous one (a looping bag) starts tracks and filters afresh (``restarts``).
The RPSM's numba kernels as in rpsm_node (``ros.kernel_start``: a cold cache compiles in a child process).
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np
from geometry_msgs.msg import PoseArray
from sensor_msgs.msg import CameraInfo
from std_msgs.msg import String

from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.core.people.estimator import PeopleEstimator
from mvpose_ros.core.pose3d.limb_priors import LimbPriors
from mvpose_ros.core.skeleton import H36M17
from mvpose_ros.errors import MvposeError
from mvpose_ros.ros.camera_cache import CameraCache
from mvpose_ros.ros.graph_params import node_rpsm_config
from mvpose_ros.ros.kernel_start import start_kernels
from mvpose_ros.ros.markers import PosePublishers
from mvpose_ros.ros.node_shell import spin_main
from mvpose_ros.ros.people_msgs import (
    HUMANS_TOPICS,
    PEOPLE_2D_SETS,
    PeoplePublishers,
    people_2d_to_numpy,
    people_2d_topics,
)
from mvpose_ros.ros.people_params import PEOPLE_PARAMS, SECTIONS, section_values
from mvpose_ros.ros.people_reports import ReportMerger
from mvpose_ros.ros.qos import output_qos, status_qos
from mvpose_ros.ros.set_node import SetNode

__all__ = ["PeopleNode", "main"]
_J = H36M17.num_joints


class PeopleNode(SetNode):
    """Thin rclpy shell around ``PeopleEstimator``; see the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__("people_node", PEOPLE_PARAMS, **kwargs)
        p = self.p
        try:
            sections = {name: cls.from_mapping(section_values(p, name)) for name, cls in SECTIONS.items()}
            priors = LimbPriors.load(p["limb_priors"]) if p["limb_priors"] else LimbPriors.default()
            config = node_rpsm_config(p, wait_kernels=False)
            self.estimator = PeopleEstimator(p["method"], sections["people_tracker"], sections["people_filter"],
                                             config, priors, p["threshold_px"], p["min_views"],
                                             p["min_confidence"], (p["heatmap_width"], p["heatmap_height"]),
                                             p["sigma"])
        except MvposeError as exc:
            raise MvposeError(f"people_node: {exc}") from exc
        self.kernels = start_kernels(self, config, p["method"])
        self.assemble(("people", "info"), (), 1)
        self.camera_cache = CameraCache()
        for cam in self.cameras:
            self.subscribe_part(PoseArray, cam, "people", people_2d_topics(cam)["people"], output_qos(10))
            self.subscribe_part(CameraInfo, cam, "info", people_2d_topics(cam)["info"], output_qos(10))
        self.reports = ReportMerger(self.cameras)
        self.reports_topic = self.resolve_topic_name(PEOPLE_2D_SETS)
        self.create_subscription(String, PEOPLE_2D_SETS, self._on_people_report, output_qos(10))
        self.people_pubs = PeoplePublishers(self, p["world_frame"], output_qos(10))
        self.pose_pubs = PosePublishers(self, p["world_frame"], output_qos(10))
        self.people_out = 0
        self.status_pub = self.create_publisher(String, HUMANS_TOPICS["status"], status_qos())
        self.create_timer(p["status_period"], self.publish_status)

    def _on_people_report(self, msg: String) -> None:
        """A 2D node's set report; with several 2D nodes (camera subsets) a set goes on once all have reported."""
        try:
            merged = self.reports.add(msg.data, self.reports_topic)
        except MvposeError as exc:
            return self.invalid_input(PEOPLE_2D_SETS, exc)
        for report in merged:
            if not report.cameras:  # no 2D node answered (all dropped it: thinned, or no image decoded): nothing
                self.count_drop("no_cameras_reported")  # will come, and an empty set would hold the newer ones back
                continue
            self._hand_out(self.sets.expect(report.stamp_ns, report.cameras, time.monotonic(), report.capture_ns))

    def _people(self, cam: str, parts: dict) -> tuple[np.ndarray, np.ndarray]:
        return people_2d_to_numpy(parts["people"], self.topics[cam]["people"], _J)

    def on_set(self, entry) -> None:
        views = self.views(entry, self.camera_cache, self._people)
        if len(views) < self.p["min_views"]:
            return self.count_drop("too_few_views")
        rig = CameraRig(tuple(v.camera for v in views))
        found = self.estimator(entry.stamp_ns * 1e-9, [v.value[0] for v in views], [v.value[1] for v in views], rig)
        keep = found.confirmed
        self.people_pubs.publish(found.ids[keep], found.joints[keep], found.std[keep], entry.stamp_ns,
                                 self._taken(found.detections[keep], views), list(self.cameras))
        if found.longest >= 0:
            self.pose_pubs.publish(found.joints[found.longest], found.confidence[found.longest], entry.stamp_ns)
        else:
            self.pose_pubs.publish(np.full((_J, 3), np.nan), np.zeros(_J), entry.stamp_ns)
        self.people_out += len(keep)
        self.outputs += 1

    def _taken(self, detections: np.ndarray, views: list) -> np.ndarray:
        """(P, V') detection index per person in the set's views -> (P, C) over every camera (-1: not in the set)."""
        taken = np.full((len(detections), len(self.cameras)), -1, dtype=int)
        taken[:, [self.cameras.index(v.cam) for v in views]] = detections
        return taken

    def publish_status(self) -> None:
        status = self.base_status() | {"sets_out": self.outputs, "people_out": self.people_out,
                                       "method": self.p["method"], "restarts": self.estimator.restarts,
                                       "reports": self.reports.stats(), "kernels": self.kernels.summary()}
        self.status_pub.publish(String(data=json.dumps(status)))
        self.diagnostics.update(status)

    def destroy_node(self) -> None:
        if getattr(self, "kernels", None) is not None:  # absent where the constructor failed
            self.kernels.close()
        super().destroy_node()


def main(args=None) -> int:
    """Run people_node until Ctrl-C or shutdown; returns 2 on a parameter error."""
    return spin_main(PeopleNode, args, "people_node")


if __name__ == "__main__":
    sys.exit(main())
