"""Evaluation reports: MPJPE per joint and per action in millimetres, JSON and markdown files."""

import json

import numpy as np

from mvpose_ros.io.synthetic import load_motion
from mvpose_ros.ros.eval_report import evaluation_report, report_markdown, write_report


def test_report_per_joint_and_action_in_millimetres(tmp_path):
    gt = load_motion().joints[:6]
    offset = np.zeros((6, 17, 3))
    offset[..., 0] = np.where(np.arange(6) < 3, 0.010, 0.030)[:, None]  # 10 mm then 30 mm errors
    pred = gt + offset
    pred[5, 2] = np.nan  # one missing joint
    report = evaluation_report(pred, gt, ["walk"] * 3 + ["sit"] * 3, {"pose": 1, "gt": 0})
    assert report["frames"] == 6 and report["missing_joints"] == 1 and report["unmatched"] == {"pose": 1, "gt": 0}
    assert report["per_action_mm"]["walk"] == 10.0 and report["per_action_mm"]["sit"] == 30.0
    assert report["per_action_mm"]["Average"] == 20.0
    assert report["mpjpe_mm"] == round((3 * 17 * 10 + (3 * 17 - 1) * 30) / (6 * 17 - 1), 3)
    assert report["per_joint_mm"]["pelvis"] == 20.0 and report["per_joint_mm"]["r_knee"] == round(
        (3 * 10 + 2 * 30) / 5, 3)
    paths = write_report(report, tmp_path / "out")
    assert json.loads(paths[0].read_text()) == report
    text = paths[1].read_text()
    assert "| walk | 10.0 |" in text and "| r_knee | 18.0 |" in text and text == report_markdown(report)


def test_an_empty_report_has_no_numbers():
    report = evaluation_report(np.zeros((0, 17, 3)), np.zeros((0, 17, 3)), [])
    assert report["frames"] == 0 and report["mpjpe_mm"] is None and "n/a" in report_markdown(report)
