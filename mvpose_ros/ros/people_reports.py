"""people_node's view of ``people_2d/sets`` when several 2D nodes share the cameras (no rclpy: plain Python).

The 2D stage scales over processes by camera subsets: each people_2d_node serves its ``cameras`` and
reports, per set, the cameras it answered and its ``group`` (every camera it serves). people_node
takes one report per set, so ``ReportMerger`` joins the reports of one stamp: a set's merged report
goes out once the groups reported so far cover every camera people_node follows, holding the union of
the cameras answered. A report without ``group`` (one 2D node for all cameras, or another producer of
plain set reports) is whole and passes at once. At most ``max_pending`` stamps wait; beyond that the
oldest goes out with what it has (``overflowed``): a 2D node that stopped reporting costs its cameras,
not the set. Until then people_node's own set timeout flushes such a set with the cameras it has.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

from mvpose_ros.errors import MvposeError
from mvpose_ros.ros.stamp_sets import SetReport, read_set_report

__all__ = ["ReportMerger", "report_group"]


def report_group(data: str, topic: str) -> list[str] | None:
    """The ``group`` of a set report (the cameras its 2D node serves), None when it has none.

    Raises MvposeError naming ``topic`` when ``group`` is not a list of camera names.
    """
    try:
        group = json.loads(data).get("group")
    except (ValueError, AttributeError) as exc:
        raise MvposeError(f"{topic}: malformed set report ({exc!r})") from exc
    if group is None:
        return None
    if not isinstance(group, list) or not all(isinstance(c, str) for c in group):
        raise MvposeError(f"{topic}: set report 'group' must be a list of camera names, got {group!r}")
    return group


class ReportMerger:
    """Set reports of several 2D nodes -> one per set (module docstring); ``cameras``: people_node's."""

    def __init__(self, cameras: Sequence[str], max_pending: int = 60) -> None:
        self.cameras = tuple(cameras)
        self.max_pending = int(max_pending)
        self.pending: dict[int, tuple[set[str], set[str], dict[str, int]]] = {}  # stamp -> answered, covered, capture
        self.merged = 0
        self.overflowed = 0

    def add(self, data: str, topic: str) -> list[SetReport]:
        """One report's JSON text; returns the merged reports it completes (raises MvposeError if malformed)."""
        report = read_set_report(data, topic)
        group = report_group(data, topic)
        if group is None:
            return [report]
        answered, covered, capture = self.pending.setdefault(report.stamp_ns, (set(), set(), {}))
        answered.update(report.cameras)
        covered.update(group)
        capture.update(report.capture_ns)
        out = []
        if covered.issuperset(self.cameras):
            out.append(self._merged(report.stamp_ns))
        while len(self.pending) > self.max_pending:
            self.overflowed += 1
            out.append(self._merged(min(self.pending)))
        return out

    def _merged(self, stamp_ns: int) -> SetReport:
        answered, _, capture = self.pending.pop(stamp_ns)
        self.merged += 1
        return SetReport(stamp_ns, [c for c in self.cameras if c in answered], capture)

    def stats(self) -> dict:
        """JSON-ready counters."""
        return {"merged": self.merged, "overflowed": self.overflowed, "pending": len(self.pending)}
