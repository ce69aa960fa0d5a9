"""`mvpose run` with a 2D source that reads pixels (the network): seconds per set on a CPU, no set lost for it.

Before replay waited ``SLOW_SET_TIMEOUT`` for such sets, its 2 s ``in_flight_timeout`` counted them lost and the
run ended before the first pose (measured: 4 frames in, 0 poses out, each set 6-10 s on the loaded 2 cores).
"""

import json

import pytest
import yaml

from mvpose_ros.cli import main
from mvpose_ros.stages.evaluation_stage import SHIPPED_CHECKPOINT

FRAMES = 3


@pytest.fixture
def one_torch_thread():
    """One torch thread, as in test_network_crops: its OpenMP workers spin-wait for the cores other CI jobs hold."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _write_params(path, fusion: dict, replay: dict | None = None) -> None:
    sections = {"fusion_node": {"ros__parameters": fusion},
                "rpsm_node": {"ros__parameters": {"method": "triangulation"}}}
    if replay is not None:
        sections["replay_node"] = {"ros__parameters": replay}
    path.write_text(yaml.safe_dump(sections))


def test_replay_waits_for_slow_sources_unless_the_file_says_otherwise(tmp_path):
    from mvpose_ros.ros.graph import SLOW_SET_TIMEOUT, replay_timeout

    plain, own = tmp_path / "plain.yaml", tmp_path / "own.yaml"
    _write_params(plain, {"source": "network"})
    _write_params(own, {"source": "network"}, {"in_flight_timeout": 5.0})
    assert replay_timeout(plain, True) == {"in_flight_timeout": SLOW_SET_TIMEOUT}
    assert replay_timeout(None, True) == {"in_flight_timeout": SLOW_SET_TIMEOUT}
    assert replay_timeout(own, True) == {}  # the parameter file's 5 s stays
    assert replay_timeout(plain, False) == {}  # ground truth: replay's default


def test_mvpose_run_loses_no_set_of_a_network_source(tmp_path, monkeypatch, capsys, one_torch_thread):
    pytest.importorskip("rclpy", reason="rclpy is not installed")
    from test_graph_run import free_domain

    from mvpose_ros.ros.graph import SLOW_SET_TIMEOUT

    bag, config = tmp_path / "bag", tmp_path / "graph.yaml"
    assert main(["convert", "synthetic", "--frames", str(FRAMES), "--stride", "5", "--scale", "0.25",
                 "--raw-images", "--out", str(bag), "--quiet"]) == 0
    capsys.readouterr()
    _write_params(config, {"source": "network", "checkpoint": str(SHIPPED_CHECKPOINT), "input_width": 128,
                           "input_height": 128})  # no replay_node section: run_graph picks the wait
    free_domain(monkeypatch, "slow_source")
    assert main(["run", "--config", str(config), "--bag", str(bag), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["frames_in"] == FRAMES and summary["poses_out"] == FRAMES, summary
    assert summary["frames_lost_in_flight"] == 0 and summary["sets_dropped"] == 0
    assert summary["in_flight_timeout_s"] == SLOW_SET_TIMEOUT  # also where a fast host would not have lost any
