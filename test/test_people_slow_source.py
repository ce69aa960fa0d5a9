"""`mvpose run` on the people graph: a pixel-reading 2D source (blazepose_multi) gets replay's SLOW_SET_TIMEOUT in
flight, as a network / BlazePose fusion_node does; the ground-truth keypoints source keeps the 2 s."""

import json

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

from test_graph_run import free_domain  # noqa: E402
from test_people_graph import convert_real_clip, keypoints_config, two_person_bag  # noqa: E402

from mvpose_ros.cli import main  # noqa: E402
from mvpose_ros.ros.graph import SLOW_SET_TIMEOUT  # noqa: E402
from mvpose_ros.ros.graph_params import REPLAY_PARAMS  # noqa: E402

FAST_TIMEOUT = next(s.default for s in REPLAY_PARAMS if s.name == "in_flight_timeout")


def run_json(argv, capsys) -> dict:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_blazepose_people_graph_waits_for_slow_sets(tmp_path, monkeypatch, capsys):
    from test_sync_node import REPO

    bag = tmp_path / "clip"
    convert_real_clip(bag, 6, capsys)
    free_domain(monkeypatch, "people_slow_source")
    # the shipped file, which sets no in_flight_timeout: the run chooses it
    summary = run_json(["run", "--config", str(REPO / "config" / "graph_real_multi.yaml"), "--bag", str(bag),
                        "--json"], capsys)
    assert summary["people_2d_source"] == "blazepose_multi"
    assert summary["in_flight_timeout_s"] == SLOW_SET_TIMEOUT
    assert summary["frames_in"] == 6 and summary["poses_out"] == 6 and summary["frames_lost_in_flight"] == 0


def test_keypoints_people_graph_keeps_the_fast_timeout(tmp_path, monkeypatch, capsys):
    bag = tmp_path / "two"
    two_person_bag(bag, 4)
    free_domain(monkeypatch, "people_fast_source")
    summary = run_json(["run", "--config", str(keypoints_config(tmp_path)), "--bag", str(bag), "--json"], capsys)
    assert summary["people_2d_source"] == "keypoints"
    assert summary["in_flight_timeout_s"] == FAST_TIMEOUT and summary["poses_out"] == 4
