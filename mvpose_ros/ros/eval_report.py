"""Evaluation of estimated against ground-truth poses (no rclpy): MPJPE per joint and per action, JSON + markdown.

Errors are computed in metres (``core.evaluation.metrics``) and reported in millimetres. ``PoseMatches``
pairs eval_node's two pose streams: each pose with the ground truth *at its stamp*, the sample of that
stamp or the linear blend of the two around it (``stamp_sets.SampledPairs``), so poses of cameras that
are not hardware-synchronized (stamped with their set's time, off the mocap clock) are evaluated too.
Each ground truth is labelled with the dataset's action; a blended one takes its nearer sample's.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mvpose_ros.core.evaluation.metrics import missing_joints, mpjpe, mpjpe_per_action, mpjpe_per_joint
from mvpose_ros.core.skeleton import H36M17, Skeleton
from mvpose_ros.ros.stamp_sets import SampledPairs

__all__ = ["evaluation_report", "report_markdown", "write_report", "PoseMatches"]


def _mm(value: float) -> float | None:
    return None if not math.isfinite(value) else round(value * 1000.0, 3)


def evaluation_report(pred: np.ndarray, gt: np.ndarray, actions: Sequence[str], unmatched: dict | None = None,
                      skeleton: Skeleton = H36M17) -> dict:
    """MPJPE (mm) overall, per joint and per action of (F, J, 3) metre poses; None where nothing is valid."""
    pred = np.asarray(pred, dtype=np.float64).reshape(-1, skeleton.num_joints, 3)
    gt = np.asarray(gt, dtype=np.float64).reshape(-1, skeleton.num_joints, 3)
    report = {"frames": int(len(pred)), "unmatched": dict(unmatched or {}), "mpjpe_mm": None,
              "per_joint_mm": {}, "per_action_mm": {}, "missing_joints": 0}
    if len(pred):
        report["mpjpe_mm"] = _mm(mpjpe(pred, gt))
        report["per_joint_mm"] = {n: _mm(v) for n, v in zip(skeleton.joint_names, mpjpe_per_joint(pred, gt))}
        report["per_action_mm"] = {a: _mm(v) for a, v in mpjpe_per_action(pred, gt, list(actions)).items()}
        report["missing_joints"] = int(missing_joints(pred, gt))
    return report


def report_markdown(report: dict) -> str:
    """The report as a markdown page: summary, per-action and per-joint tables."""
    def cell(value):
        return "n/a" if value is None else f"{value:.1f}"

    lines = ["# 3D pose evaluation", "", f"- frames matched: {report['frames']}",
             f"- MPJPE: {cell(report['mpjpe_mm'])} mm", f"- missing joints: {report['missing_joints']}",
             f"- unmatched: {json.dumps(report['unmatched'])}", "", "| action | MPJPE (mm) |", "|---|---:|"]
    lines += [f"| {a} | {cell(v)} |" for a, v in report["per_action_mm"].items()]
    lines += ["", "| joint | MPJPE (mm) |", "|---|---:|"]
    lines += [f"| {j} | {cell(v)} |" for j, v in report["per_joint_mm"].items()]
    return "\n".join(lines) + "\n"


def write_report(report: dict, output_dir: str | Path) -> list[Path]:
    """Write ``eval.json`` and ``eval.md`` into ``output_dir`` (created); returns the paths."""
    folder = Path(output_dir)
    folder.mkdir(parents=True, exist_ok=True)
    paths = [folder / "eval.json", folder / "eval.md"]
    paths[0].write_text(json.dumps(report, indent=2) + "\n")
    paths[1].write_text(report_markdown(report))
    return paths


class PoseMatches:
    """Estimated poses matched to the ground truth at their stamps: ``matched`` (stamp, pose, gt, action) tuples.

    A ground truth takes the ``action`` current when it arrives; before the first one is known (None), the
    metadata comes on another topic and may be overtaken, so those frames take the first action set.
    ``max_gap`` (s): ground truths further apart are not blended (a pose in that gap is unmatched).
    """

    def __init__(self, max_waiting: int = 1000, max_gap: float = 1.0) -> None:
        self.pairs = SampledPairs(("pose", "gt"), max_waiting, max_gap)
        self.matched: list[tuple[int, np.ndarray, np.ndarray, str | None]] = []
        self.actions: dict[int, str | None] = {}
        self.action: str | None = None

    def add(self, side: str, stamp_ns: int, joints: np.ndarray) -> None:
        """One (J, 3) pose of ``side`` 'pose' or 'gt'; the matches it completes join ``matched``."""
        if side == "gt":
            self.actions[int(stamp_ns)] = self.action
        self._keep(self.pairs.add(side, stamp_ns, joints))

    def finish(self) -> None:
        """The streams ended: poses after the last ground truth by up to half its interval are matched too."""
        self._keep(self.pairs.finish())

    def _keep(self, pairs) -> None:
        for stamp, pose, gt, (t0, t1) in pairs:
            nearer = t0 if abs(stamp - t0) <= abs(t1 - stamp) else t1
            self.matched.append((stamp, pose, gt, self.actions.get(nearer)))
        kept = self.pairs.track.values
        if len(self.actions) > 2 * len(kept) + 16:
            self.actions = {s: a for s, a in self.actions.items() if s in kept}

    def set_action(self, action: str) -> None:
        """The dataset's current action; the frames still without one (matched or waiting) take it."""
        self.action = action
        self.matched = [(s, p, g, action if a is None else a) for s, p, g, a in self.matched]
        self.actions = {s: action if a is None else a for s, a in self.actions.items()}

    def report(self) -> dict:
        """``evaluation_report`` of every match of (17, 3) poses so far ('unknown' for a frame without action)."""
        shapes_ok = [m for m in self.matched if m[1].shape == m[2].shape == (17, 3)]
        pred = np.array([m[1] for m in shapes_ok]).reshape(-1, 17, 3)
        gt = np.array([m[2] for m in shapes_ok]).reshape(-1, 17, 3)
        return evaluation_report(pred, gt, [m[3] or "unknown" for m in shapes_ok], self.pairs.unmatched)

    def recent_mpjpe_mm(self, frames: int = 50) -> float | None:
        """Mean MPJPE (mm) of the last ``frames`` matches of equal shapes; None when none is finite."""
        last = [mpjpe(m[1], m[2]) * 1000 for m in self.matched[-frames:] if m[1].shape == m[2].shape]
        return float(np.nanmean(last)) if last and np.isfinite(last).any() else None
