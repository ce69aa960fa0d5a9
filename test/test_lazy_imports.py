"""Nodes and paths that never run a network start without torch (and without OpenCV, numba or LiteRT where
they do not use them): each import runs in a fresh interpreter, which reports what it loaded."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "cv2", "numba", "ai_edge_litert", "mediapipe")

_PROBE = """
import importlib, json, sys
heavy = {heavy!r}
report = {{}}
for name in {modules!r}:
    before = {{m for m in heavy if m in sys.modules}}
    importlib.import_module(name)
    report[name] = sorted(m for m in heavy if m in sys.modules and m not in before)
print(json.dumps(report))
"""


def loaded_by(modules: list[str]) -> dict[str, list[str]]:
    """{module: heavy modules its import loaded}, imported one after the other in one fresh interpreter."""
    code = _PROBE.format(heavy=HEAVY, modules=modules)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=REPO)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


#: Modules whose import must load none of ``HEAVY`` (listed in an order where each starts from a clean slate
#: for what it adds: a later one cannot hide behind an earlier one's load, since any load fails the test).
LIGHT = [
    "mvpose_ros.ros.graph_params",
    "mvpose_ros.core.geometry.triangulation",
    "mvpose_ros.core.pose3d.estimate",
    "mvpose_ros.ros.nodes.replay_node",
    "mvpose_ros.ros.nodes.sync_node",
    "mvpose_ros.ros.nodes.rpsm_node",
    "mvpose_ros.ros.nodes.eval_node",
    "mvpose_ros.ros.nodes.people_node",
    "mvpose_ros.ros.nodes.fusion_node",
]


def test_graph_modules_without_a_network_import_no_torch_opencv_numba_or_litert():
    pytest.importorskip("rclpy", reason="rclpy is not installed")
    report = loaded_by(LIGHT)
    assert report == {name: [] for name in LIGHT}


@pytest.mark.parametrize("node,cls,params,heavy", [
    ("rpsm_node", "RpsmNode", {"method": "triangulation"}, []),
    ("fusion_node", "FusionNode", {"source": "ground_truth"}, []),
    ("rpsm_node", "RpsmNode", {"method": "rpsm"}, ["numba", "torch"]),  # the PSM samples with torch
    ("fusion_node", "FusionNode", {"source": "ground_truth", "epipolar": "sum"}, ["torch"]),
])
def test_a_started_node_loads_what_its_parameters_use(node, cls, params, heavy):
    """Constructed as ``mvpose run`` builds it: torch only for the methods and stages that run it."""
    pytest.importorskip("rclpy", reason="rclpy is not installed")
    code = f"""
import json, os, sys, rclpy
from rclpy.parameter import Parameter
from mvpose_ros.ros.nodes.{node} import {cls}
context = rclpy.Context()
rclpy.init(context=context, domain_id=180 + os.getpid() % 40)
made = {cls}(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in {params!r}.items()])
print(json.dumps(sorted(m for m in {HEAVY!r} if m in sys.modules)))
made.destroy_node()
rclpy.shutdown(context=context)
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=REPO)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout.strip().splitlines()[-1]) == heavy


def test_the_probe_sees_a_heavy_import():
    """The check is real: the network's modules do load torch, the person crops OpenCV."""
    report = loaded_by(["mvpose_ros.core.heatmaps.maps", "mvpose_ros.core.fusion", "mvpose_ros.stages.person_crops"])
    assert report["mvpose_ros.core.heatmaps.maps"] == []
    assert "torch" in report["mvpose_ros.core.fusion"] and "cv2" in report["mvpose_ros.stages.person_crops"]


def test_triangulation_runs_without_torch():
    """An rpsm_node method that never samples heatmaps (triangulation) keeps torch out at run time too."""
    code = """
import sys
import numpy as np
from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.heatmaps.grid import heatmap_camera
from mvpose_ros.core.heatmaps.maps import render_gaussians
from mvpose_ros.core.pose3d.estimate import estimate_pose
from mvpose_ros.core.pose3d.pictorial import RpsmConfig
from mvpose_ros.core.geometry.camera import CameraRig
rig = CameraRig(tuple(heatmap_camera(c, 64, 64) for c in load_shipped_rig("h36m_S9")))
joints = np.random.default_rng(0).normal(0.0, 0.3, (17, 3)) + [0.0, 0.0, 1.0]
maps = render_gaussians(rig.project(joints), 64, 64, 2.0)
found, confidence = estimate_pose(maps, rig, "triangulation", RpsmConfig(), None)
assert np.abs(found - joints).max() < 0.02, np.abs(found - joints).max()
print("torch" in sys.modules)
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=REPO)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "False"
