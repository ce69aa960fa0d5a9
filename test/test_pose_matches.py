"""PoseMatches: eval_node's poses and ground truths paired by stamp, labelled with the dataset's action."""

import numpy as np
import pytest

from mvpose_ros.io.synthetic import load_motion
from mvpose_ros.ros.eval_report import PoseMatches


def test_frames_pair_by_stamp_and_take_the_action_current_with_their_ground_truth():
    gt = load_motion().joints[:4]
    matches = PoseMatches(max_waiting=10)
    matches.add("gt", 1, gt[0])  # before any metadata: no action yet
    matches.add("pose", 1, gt[0] + [0.010, 0, 0])
    matches.add("gt", 2, gt[1])  # waiting for its pose when the action comes
    matches.set_action("walk")
    matches.add("pose", 2, gt[1] + [0.010, 0, 0])
    matches.set_action("sit")
    matches.add("pose", 3, gt[2] + [0.030, 0, 0])  # the pose first this time
    matches.add("gt", 3, gt[2])
    assert [(m[0], m[3]) for m in matches.matched] == [(1, "walk"), (2, "walk"), (3, "sit")]
    report = matches.report()
    assert report["frames"] == 3 and report["per_action_mm"]["walk"] == 10.0 and report["per_action_mm"]["sit"] == 30.0
    assert matches.recent_mpjpe_mm() == pytest.approx(50 / 3) and matches.recent_mpjpe_mm(1) == pytest.approx(30.0)


def test_older_frames_without_partner_are_unmatched_and_bad_shapes_are_not_evaluated():
    gt = load_motion().joints[:3]
    matches = PoseMatches(max_waiting=10)
    assert matches.report()["frames"] == 0 and matches.recent_mpjpe_mm() is None
    matches.add("pose", 1, gt[0])  # its ground truth never comes
    matches.add("gt", 2, gt[1][:5])  # a 5-joint ground truth
    matches.add("pose", 2, gt[1][:5])
    assert matches.pairs.unmatched == {"pose": 1, "gt": 0} and len(matches.matched) == 1
    report = matches.report()
    assert report["frames"] == 0 and report["unmatched"] == {"pose": 1, "gt": 0}
    assert matches.recent_mpjpe_mm() == 0.0 and matches.matched[0][3] is None
    assert matches.report() == PoseMatches().report() | {"unmatched": {"pose": 1, "gt": 0}}
    nan = np.full((17, 3), np.nan)
    matches.add("pose", 3, nan)
    matches.add("gt", 3, gt[2])
    assert matches.recent_mpjpe_mm() == 0.0  # the NaN frame does not poison the running mean
