"""What every node of the graph shares: typed parameters, the rig, counters, status, and ``main``.

``GraphNode`` declares its ParamSpecs (values in ``self.p``), checks the camera namespaces, opens the
rig source when it has a ``rig_file`` parameter, and counts invalid inputs per camera and dropped
sets per reason; ``diagnostics`` publishes each status on ``/diagnostics``. ``spin_main`` is the
body of every node's ``main``: the shared-memory profile, the heap tuning (``heap``), init, spin
(EventsExecutor unless ``MVPOSE_EXECUTOR=single``), and exit code 2
with a one-line message on a parameter error.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from mvpose_ros.errors import MvposeError
from mvpose_ros.ros.diagnostics import NodeDiagnostics
from mvpose_ros.ros.heap import keep_freed_memory
from mvpose_ros.ros.params import declare_parameters
from mvpose_ros.ros.qos import use_shm_profile
from mvpose_ros.ros.rig_source import RigSource
from mvpose_ros.ros.sync import camera_topics

__all__ = ["EXECUTOR_ENV", "GraphNode", "make_executor", "spin_main", "spin_node"]


class GraphNode(Node):
    """Node base: ``p`` (parameters), ``cameras``, ``rig`` (RigSource or None), ``invalid``, ``drops``."""

    def __init__(self, name: str, specs, **kwargs) -> None:
        super().__init__(name, **kwargs)
        self.p = declare_parameters(self, specs)
        self.cameras = tuple(self.p.get("cameras", ()))
        if len(set(self.cameras)) != len(self.cameras):
            raise MvposeError(f"{name}: parameter 'cameras' must be unique, got {list(self.cameras)}")
        for cam in self.cameras:
            camera_topics(cam)
        self.rig = RigSource(self, self.p["rig_file"]) if "rig_file" in self.p else None
        self.invalid = {cam: 0 for cam in self.cameras}
        self.drops: dict[str, int] = {}
        self.outputs = 0
        self.sets = None
        self.backlog: list = []
        self.diagnostics = NodeDiagnostics(self)  # /diagnostics beside the JSON status (ros.diagnostics)

    def with_rig(self, entries: list) -> list:
        """Sets that can run now: held back (up to 100, the oldest dropped as 'no_rig') until the rig is known."""
        self.backlog += entries
        if self.rig is None or self.rig.rig is not None:
            ready, self.backlog = self.backlog, []
            return ready
        while len(self.backlog) > 100:
            self.backlog.pop(0)
            self.count_drop("no_rig")
        return []

    def invalid_input(self, cam: str, exc: Exception) -> None:
        """Count and log (throttled per camera) one bad input of ``cam``; the message names its topic."""
        self.invalid[cam] = self.invalid.get(cam, 0) + 1
        self.get_logger().get_child(cam).warning(f"skipping input: {exc}", throttle_duration_sec=1.0)

    def count_drop(self, reason: str) -> None:
        """Count one set that produced no output."""
        self.drops[reason] = self.drops.get(reason, 0) + 1

    def base_status(self) -> dict:
        """JSON-ready status shared by the graph's nodes."""
        status = {"cameras": list(self.cameras), "invalid": dict(self.invalid), "dropped": dict(self.drops)}
        if self.sets is not None:
            status |= self.sets.stats() | {"degraded": self.sets.degraded(time.monotonic()),
                                           "sets_seen": self.sets.created, "sets_unreported": self.sets.unreported}
        if self.rig is not None:
            status["rig"] = self.rig.rig is not None
        return status


#: Environment variable choosing the executor of a node process: ``events`` (default) or ``single``.
EXECUTOR_ENV = "MVPOSE_EXECUTOR"


def make_executor(context=None):
    """The executor of a node process, per ``MVPOSE_EXECUTOR``.

    rclpy's EventsExecutor dispatches a callback for about 0.22 ms of CPU against 0.55-0.75 ms for the
    SingleThreadedExecutor, whose wait set is rebuilt in Python on every spin (bench/results/executor.json).
    ``single`` falls back to the stock executor should the experimental one misbehave.
    """
    choice = os.environ.get(EXECUTOR_ENV, "events")
    if choice not in ("events", "single"):
        raise MvposeError(f"environment variable {EXECUTOR_ENV}: '{choice}' is not one of ['events', 'single']")
    if choice == "single":
        return SingleThreadedExecutor(context=context)
    from rclpy.experimental import EventsExecutor

    # It turns on faulthandler for sys.stderr, which needs a file descriptor (pytest's capture has none).
    with contextlib.redirect_stderr(sys.__stderr__ or sys.stderr):
        return EventsExecutor(context=context)


def spin_node(node, executor) -> None:
    """Spin ``node`` until its context shuts down (SIGINT/SIGTERM included).

    ``EventsExecutor.spin()`` busy-waits and never sees the shutdown a signal causes; bounded
    ``spin_once`` calls do both right, so every executor is driven this way.
    """
    executor.add_node(node)
    try:
        while node.context.ok():
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.remove_node(node)


def spin_main(node_class, args=None, name: str | None = None) -> int:
    """Run one node until Ctrl-C or shutdown; 2 (one line on stderr) on an MvposeError."""
    use_shm_profile()
    keep_freed_memory()
    try:
        with rclpy.init(args=args):
            executor = make_executor()
            node = node_class()
            try:
                spin_node(node, executor)
            finally:
                node.destroy_node()
                executor.shutdown()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except MvposeError as exc:
        print(f"{name or node_class.__name__}: error: {exc}", file=sys.stderr)
        return 2
    return 0
