"""How node processes spin: the executor choice, idle CPU, and a clean exit on SIGTERM and SIGINT."""

import os
import signal
import subprocess
import sys
import time
import zlib
from pathlib import Path

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

from mvpose_ros.errors import MvposeError  # noqa: E402
from mvpose_ros.ros.node_shell import EXECUTOR_ENV, make_executor  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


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
def test_an_idle_node_sleeps_and_stops_on_a_signal(executor, sig):
    domain = 1 + zlib.crc32(f"node-shell-{executor}-{sig}-{os.getpid()}".encode()) % 101
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               **{EXECUTOR_ENV: executor})
    proc = subprocess.Popen([sys.executable, "-m", "mvpose_ros.ros.nodes.rpsm_node", "--ros-args", "-p",
                             "rig_file:=h36m_S9"], env=env, cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        # Start-up (imports, rig, executor) takes seconds of CPU, more on a loaded host: a fixed wait before
        # measuring once read start-up as busy-waiting. Measure 2-s windows until two in a row are idle; a
        # busy-waiting executor is never idle, however long it is given, so the check still catches it.
        windows, deadline = [], time.monotonic() + 90
        while time.monotonic() < deadline and not (len(windows) >= 2 and max(windows[-2:]) < 0.5):
            assert proc.poll() is None, proc.stdout.read()
            before = cpu_seconds(proc.pid)
            time.sleep(2.0)
            windows.append(cpu_seconds(proc.pid) - before)
        assert len(windows) >= 2 and max(windows[-2:]) < 0.5, \
            f"rpsm_node never idled: CPU s per 2-s window {[round(w, 2) for w in windows]} (busy-waiting executor?)"
        proc.send_signal(sig)
        assert proc.wait(timeout=30) == 0, proc.stdout.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
