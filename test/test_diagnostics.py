"""/diagnostics: each node's JSON status as a DiagnosticStatus, its level judged on what changed since the last."""

import json
import time

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")
pytest.importorskip("diagnostic_msgs", reason="diagnostic_msgs is not installed (pip install ros-diagnostic-msgs)")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402

from mvpose_ros.ros.diagnostics import ERROR, OK, STALE, WARN, assess, key_values  # noqa: E402

CAMS = ["cam_0", "cam_1"]


def fusion_status(sets_out, invalid=(0, 0), dropped=None, degraded=(), rig=True, sets_seen=5):
    return {"cameras": CAMS, "invalid": dict(zip(CAMS, invalid)), "dropped": dict(dropped or {}),
            "degraded": list(degraded), "rig": rig, "sets_seen": sets_seen, "sets_out": sets_out}


def test_levels_follow_what_changed_since_the_last_report():
    first = fusion_status(5)
    assert assess(first) == (OK, "ok")
    bad = fusion_status(9, invalid=(0, 1), dropped={"bad_image": 1})
    assert assess(bad, first) == (WARN, "1 invalid, 1 dropped since the last report")
    # the burst is over: the same counts again, output flowing -> OK again
    assert assess(fusion_status(12, invalid=(0, 1), dropped={"bad_image": 1}), bad) == (OK, "ok")
    # problems and nothing out since the last report: every set failed
    level, message = assess(fusion_status(9, invalid=(3, 1), dropped={"bad_image": 4}), bad)
    assert level == ERROR and message.startswith("nothing out since the last report")


def test_silent_cameras_missing_rig_and_skipped_topics():
    level, message = assess(fusion_status(5, degraded=["cam_1"]), fusion_status(4))
    assert level == WARN and message == "silent cameras: cam_1"
    assert assess(fusion_status(5, degraded=CAMS), fusion_status(5))[0] == STALE
    level, message = assess(fusion_status(0, rig=False, dropped={"no_rig": 2}), None)
    assert level == ERROR and "/rig/calibration" in message
    assert assess(fusion_status(0, rig=False, sets_seen=0)) == (WARN, "waiting for the rig")
    replay = {"messages": 10, "frames": 2, "lost": 0, "skipped_topics": ["/tf_static"]}
    assert assess(replay) == (WARN, "not played: /tf_static")
    sync = {"cameras": CAMS, "sets_emitted": 20, "sets_dropped": {"no_match": 1},
            "messages_dropped": {"cam_0": {"old": 2}, "cam_1": {}}, "invalid": {"cam_0": 0, "cam_1": 0},
            "degraded": []}
    level, message = assess(sync, sync | {"sets_emitted": 10, "sets_dropped": {}, "messages_dropped": {}})
    assert level == WARN and "1 sets dropped" in message and "2 messages dropped" in message


def test_key_values_flatten_the_json():
    pairs = dict(key_values({"invalid": {"cam_0": 1}, "degraded": ["cam_1"], "source": "network", "x": None,
                             "empty": {}}))
    assert pairs == {"invalid.cam_0": "1", "degraded": '["cam_1"]', "source": "network", "x": "null", "empty": "{}"}


def test_every_graph_node_publishes_diagnostics_over_dds():
    """Four graph nodes in one process, on a free domain: each one's status arrives on /diagnostics."""
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile
    from test_sync_node import open_free_domain

    from mvpose_ros.ros.nodes.eval_node import EvalNode
    from mvpose_ros.ros.nodes.fusion_node import FusionNode
    from mvpose_ros.ros.nodes.rpsm_node import RpsmNode
    from mvpose_ros.ros.nodes.sync_node import SyncNode

    did, context, checker, executor = open_free_domain("diagnostics")
    got: dict[str, list] = {}
    checker.create_subscription(DiagnosticArray, "/diagnostics", lambda m: [got.setdefault(s.name, []).append(s)
                                                                            for s in m.status], QoSProfile(depth=100))
    fast = [Parameter("status_period", value=0.1)]
    nodes = [SyncNode(context=context, parameter_overrides=fast),
             FusionNode(context=context, parameter_overrides=fast + [Parameter("rig_file", value="h36m_S9")]),
             RpsmNode(context=context, parameter_overrides=fast + [Parameter("rig_file", value="h36m_S9")]),
             EvalNode(context=context, parameter_overrides=fast)]
    try:
        for node in nodes:
            executor.add_node(node)
        deadline = time.monotonic() + 15
        names = {f"mvpose_ros/{n}" for n in ("sync_node", "fusion_node", "rpsm_node", "eval_node")}
        while time.monotonic() < deadline and not names <= set(got):
            executor.spin_once(timeout_sec=0.05)
    finally:
        for node in nodes:
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        checker.destroy_node()
        context.try_shutdown()
    assert names <= set(got), sorted(got)
    sync = got["mvpose_ros/sync_node"][-1]
    values = {kv.key: kv.value for kv in sync.values}
    assert json.loads(values["sets_emitted"]) == 0 and values["invalid.cam_0"] == "0"
    fusion = got["mvpose_ros/fusion_node"][-1]
    assert {kv.key: kv.value for kv in fusion.values}["source"] == "ground_truth"
    assert fusion.level in (OK.to_bytes(1, "big"), STALE.to_bytes(1, "big"))  # idle: no input yet
