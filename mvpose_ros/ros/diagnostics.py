"""Node health on ``/diagnostics`` (diagnostic_msgs/DiagnosticArray), ROS's convention, beside the JSON status.

Every node already keeps counters and publishes them as JSON on its status topic; ``NodeDiagnostics``
turns the same dict into one ``DiagnosticStatus`` per report (name ``mvpose_ros/<node>``, every field a
KeyValue, nested fields joined with '.'), so ``rqt_robot_monitor``, ``ros2 topic echo /diagnostics`` or a
diagnostic aggregator see the graph without knowing its JSON. The level (``assess``) is judged on what
changed since the node's previous report, so a burst of bad input shows once and then clears:

``STALE``  the node has cameras and every one is silent ('degraded'): no input at all;
``ERROR``  the rig is unknown while sets wait for it, or problems came and nothing went out since the last
           report (every set failed);
``WARN``   problems since the last report (invalid inputs, dropped sets or messages, lost frames,
           unmatched poses) while output still flows, some cameras silent, or bag topics not played;
``OK``     otherwise.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

__all__ = ["OK", "WARN", "ERROR", "STALE", "DIAGNOSTICS_TOPIC", "assess", "key_values", "NodeDiagnostics"]

OK, WARN, ERROR, STALE = 0, 1, 2, 3
DIAGNOSTICS_TOPIC = "/diagnostics"
#: Status fields that count things gone wrong (their integers are summed, nested or not).
PROBLEM_KEYS = ("invalid", "dropped", "sets_dropped", "messages_dropped", "lost", "unmatched")
#: Status fields that count what a node produced.
OUTPUT_KEYS = ("sets_out", "poses_out", "sets_emitted", "frames")


def _total(value: object) -> int:
    """The sum of the integers in a status field (a count, or dicts / lists of counts; booleans are not counts)."""
    if isinstance(value, bool):
        return 0
    if isinstance(value, int):
        return value
    if isinstance(value, Mapping):
        return sum(_total(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return sum(_total(v) for v in value)
    return 0


def _growth(status: Mapping, previous: Mapping | None, keys: tuple[str, ...]) -> dict[str, int]:
    """Per key, how much its count grew since ``previous`` (since start when there is none)."""
    before = previous or {}
    return {k: _total(status[k]) - _total(before.get(k)) for k in keys if k in status}


def assess(status: Mapping, previous: Mapping | None = None) -> tuple[int, str]:
    """(level, message) of a node's JSON status against its previous one (module docstring)."""
    problems = {k: n for k, n in _growth(status, previous, PROBLEM_KEYS).items() if n > 0}
    produced = sum(_growth(status, previous, OUTPUT_KEYS).values())
    cameras, degraded = list(status.get("cameras") or []), list(status.get("degraded") or [])
    found = ", ".join(f"{n} {k.replace('_', ' ')}" for k, n in problems.items())
    if cameras and set(cameras) <= set(degraded):
        return STALE, f"no input from any camera ({', '.join(cameras)})"
    if status.get("rig") is False and (status.get("sets_seen") or _total(status.get("dropped", {}).get("no_rig"))):
        return ERROR, "no rig: sets wait for /rig/calibration (or the rig_file parameter)"
    if problems and produced <= 0:
        return ERROR, f"nothing out since the last report: {found}"
    notes = [f"{found} since the last report"] if problems else []
    if degraded:
        notes.append(f"silent cameras: {', '.join(degraded)}")
    if status.get("skipped_topics"):
        notes.append(f"not played: {', '.join(status['skipped_topics'])}")
    if status.get("rig") is False:
        notes.append("waiting for the rig")
    return (WARN, "; ".join(notes)) if notes else (OK, "ok")


def key_values(status: Mapping, prefix: str = "") -> list[tuple[str, str]]:
    """(key, text) pairs of a JSON-ready dict; nested dicts give dotted keys, lists and values their JSON."""
    pairs = []
    for key, value in status.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            pairs += key_values(value, f"{name}.")
        else:
            pairs.append((name, value if isinstance(value, str) else json.dumps(value)))
    return pairs


class NodeDiagnostics:
    """Publishes ``node``'s JSON status dicts as DiagnosticArray on ``/diagnostics`` (``update``)."""

    def __init__(self, node, hardware_id: str = "") -> None:
        self.node, self.hardware_id = node, hardware_id
        self.name = f"mvpose_ros/{node.get_name()}"
        self.publisher = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self.previous: dict | None = None
        self.level, self.message = STALE, "no report yet"

    def update(self, status: Mapping) -> DiagnosticArray:
        """Assess ``status`` against the previous one, publish it, and return the message published."""
        self.level, self.message = assess(status, self.previous)
        self.previous = copy.deepcopy(dict(status))
        entry = DiagnosticStatus(level=bytes([self.level]), name=self.name, message=self.message,
                                 hardware_id=self.hardware_id,
                                 values=[KeyValue(key=k, value=v) for k, v in key_values(status)])
        msg = DiagnosticArray(status=[entry])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.publisher.publish(msg)
        return msg
