"""How node processes spin: the executor choice, idle CPU, and a clean exit on SIGTERM and SIGINT."""

import os
import signal
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

from mvpose_ros.errors import MvposeError  # noqa: E402
from mvpose_ros.ros.node_shell import EXECUTOR_ENV, make_executor  # noqa: E402


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def test_executor_choice_is_validated(monkeypatch):
    monkeypatch.setenv(EXECUTOR_ENV, "threads")
    with pytest.raises(MvposeError, match=f"environment variable {EXECUTOR_ENV}: 'threads' is not one of"):
        make_executor()


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc for CPU times")
@pytest.mark.parametrize("executor, sig", [("events", signal.SIGTERM), ("events", signal.SIGINT),
                                           ("single", signal.SIGTERM)])
def test_an_idle_node_sleeps_and_stops_on_a_signal(executor, sig, tmp_path):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from ros_harness import RosDomain, start_node
    from std_msgs.msg import String

    ros = RosDomain(f"node-shell-{executor}-{sig}")
    status = []
    ros.node.create_subscription(String, "/human_pose_3d/status", status.append, QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    log = tmp_path / "rpsm.log"
    proc = start_node("rpsm_node", ["-p", "rig_file:=h36m_S9"], dict(ros.env, **{EXECUTOR_ENV: executor}), log)
    try:
        # Spinning once its status timer has published: imports, rig and start-up are done. Start-up took more
        # than a fixed 6 s on a loaded host (read as busy-waiting), and a process blocked on reading torch from
        # disk is idle too, so neither a fixed wait nor idle CPU alone tells that the node runs.
        assert ros.spin_until(lambda: status or proc.poll() is not None, 240) and proc.poll() is None, log.read_text()
        # Then 2-s windows until two in a row are idle; a busy-waiting executor is never idle, however long it
        # is given, so the check still catches it.
        windows, deadline = [], time.monotonic() + 90
        while time.monotonic() < deadline and not (len(windows) >= 2 and max(windows[-2:]) < 0.5):
            assert proc.poll() is None, log.read_text()
            before = cpu_seconds(proc.pid)
            time.sleep(2.0)
            windows.append(cpu_seconds(proc.pid) - before)
        assert len(windows) >= 2 and max(windows[-2:]) < 0.5, \
            f"rpsm_node never idled: CPU s per 2-s window {[round(w, 2) for w in windows]} (busy-waiting executor?)"
        proc.send_signal(sig)
        assert proc.wait(timeout=30) == 0, log.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        ros.close()
