"""Short soak: 500 synchronized sets through sync_node -> fusion_node -> rpsm_node, every set accounted for.

Runs ``bench/bench_soak.py``'s chain (real H36M S9 rig scaled to 64x48, real shipped motion as ground
truth, rpsm method triangulation) on a private ROS domain in this process.
"""

import sys
from pathlib import Path

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from test_sync_node import open_free_domain  # noqa: E402


def free_domain() -> int:
    did, context, node, executor = open_free_domain("reliability_soak")
    executor.shutdown()
    node.destroy_node()
    context.try_shutdown()
    return did


def test_500_sets_none_lost_and_memory_flat():
    from bench_soak import run_soak

    result = run_soak(500, in_flight=4, timeout=5.0, sample=100, domain=free_domain())
    assert result["sets_sent"] == 500
    assert result["silently_lost"] == 0 and result["accounted"], result
    assert result["poses_out"] + sum(result["drops_counted"].values()) == 500
    assert result["poses_out"] >= 490, result  # a closed loop on one host: next to nothing is dropped
    assert result["rpsm_poses_out"] == result["poses_out"]
    assert result["invalid_inputs"] == {"sync": 0, "fusion": 0, "rpsm": 0}
    samples = [s["rss_mib"] for s in result["rss_mib"]]
    assert len(samples) == 6
    assert samples[-1] - samples[1] < 16.0, samples  # after the first 100 sets' warm-up, RSS stays flat
