"""What the DDS tests share: a free ROS domain with this test's own node, node processes on it, waits.

``RosDomain`` claims a domain nobody on this host uses now (its own rclpy Context, a checker node and
an executor) and the environment a node process needs to join it; ``spin_until`` waits for a condition,
never for a fixed time, with deadlines sized for a loaded CI host. ``start_node`` runs a graph node as
its own process, logging to a file; ``stop`` ends it with SIGINT (a clean exit), killing it only when it
hangs. Import it after ``pytest.importorskip("rclpy")``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import zlib
from collections.abc import Callable
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

REPO = Path(__file__).resolve().parents[1]


def domain_id(name: str) -> int:
    """A ROS domain (1..101) from this process and ``name``, so parallel sessions rarely start on the same."""
    return 1 + zlib.crc32(f"{os.getpid()}-{name}".encode()) % 101


def open_free_domain(name: str, node_name: str = "sync_checker"):
    """(domain, Context, checker node, executor) on a ROS domain (1..101) with no other node on it now."""
    start = domain_id(name)
    for k in range(101):
        did = 1 + (start - 1 + k) % 101
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=did)
        node = rclpy.create_node(node_name, context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        if set(node.get_node_names()) <= {node_name}:
            return did, context, node, executor
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
    pytest.skip("every ROS domain 1..101 is in use on this host")


def node_env(did: int) -> dict:
    """The environment of a node process on domain ``did``: this host only, the graph's shared-memory profile."""
    from mvpose_ros.ros.qos import shm_profile_path

    return dict(os.environ, ROS_DOMAIN_ID=str(did), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                FASTDDS_DEFAULT_PROFILES_FILE=str(shm_profile_path()), PYTHONUNBUFFERED="1")


class RosDomain:
    """A free ROS domain: ``did``, ``context``, ``node`` (this test's), ``executor``, ``env`` for node processes."""

    def __init__(self, name: str) -> None:
        self.did, self.context, self.node, self.executor = open_free_domain(name)
        self.env = node_env(self.did)

    def spin_until(self, done: Callable[[], object], timeout: float, step: float = 0.05,
                   alive: Callable[[], None] | None = None) -> bool:
        """Spin until ``done()`` or ``timeout`` s; ``alive()`` (e.g. asserting the node processes run) each turn."""
        deadline = time.monotonic() + timeout
        while not done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=step)
            if alive is not None:
                alive()
        return bool(done())

    def spin_for(self, seconds: float, step: float = 0.01) -> None:
        """Spin ``seconds`` (let messages already sent arrive; not a wait for anything)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=step)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def quiet_for(seconds: float, count: Callable[[], int]) -> Callable[[], bool]:
    """A condition for ``spin_until``: ``count()`` (e.g. poses received) is above 0 and unchanged for ``seconds``."""
    state = {"count": None, "since": time.monotonic()}

    def done() -> bool:
        now = count()
        if now != state["count"] or not now:
            state["count"], state["since"] = now, time.monotonic()
        return time.monotonic() - state["since"] >= seconds

    return done


def start_node(module: str, ros_args: list[str], env: dict, log: Path) -> subprocess.Popen:
    """``mvpose_ros.ros.nodes.<module>`` as its own process (``--ros-args`` + ``ros_args``), output to ``log``."""
    out = open(log, "w+")  # the process writes it until stopped (the file closes with this process)
    return subprocess.Popen([sys.executable, "-m", f"mvpose_ros.ros.nodes.{module}", "--ros-args", *ros_args],
                            env=env, stdout=out, stderr=subprocess.STDOUT, cwd=REPO)


def stop(proc: subprocess.Popen) -> None:
    """SIGINT and wait for a clean exit (30 s: slow on a loaded host; returncode 0 is asserted), else kill."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


class NodeProcesses:
    """Graph node processes by key, each logging to ``folder/<key>.log``: started, checked and stopped together."""

    def __init__(self, env: dict, folder: Path) -> None:
        self.env, self.folder, self.procs = env, Path(folder), {}

    def start(self, key: str, module: str, ros_args: list[str]) -> subprocess.Popen:
        self.procs[key] = start_node(module, ros_args, self.env, self.folder / f"{key}.log")
        return self.procs[key]

    def logs(self) -> dict[str, str]:
        return {k: (self.folder / f"{k}.log").read_text() for k in self.procs}

    def alive(self) -> None:
        """Assert every process still runs (an ``alive`` for ``spin_until``), with the logs as the message."""
        assert all(p.poll() is None for p in self.procs.values()), self.logs()

    def stop(self) -> None:
        for proc in self.procs.values():
            stop(proc)

    def returncodes(self) -> dict[str, int | None]:
        return {k: p.returncode for k, p in self.procs.items()}


def exit_of_bad_parameter(module: str, param: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    """Run ``module`` with one ``-p param`` (meant to be refused) to its exit, on a domain of its own."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id(module)), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return subprocess.run([sys.executable, "-m", f"mvpose_ros.ros.nodes.{module}", "--ros-args", "-p", param],
                          env=env, capture_output=True, text=True, timeout=180, cwd=cwd)
