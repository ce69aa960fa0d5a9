"""Evaluation of estimated against ground-truth poses (no rclpy): MPJPE per joint and per action, JSON + markdown.

Errors are computed in metres (``core.metrics``) and reported in millimetres.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mvpose_ros.core.evaluation.metrics import missing_joints, mpjpe, mpjpe_per_action, mpjpe_per_joint
from mvpose_ros.core.skeleton import H36M17, Skeleton

__all__ = ["evaluation_report", "report_markdown", "write_report"]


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
