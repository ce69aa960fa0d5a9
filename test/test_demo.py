"""`mvpose demo`: shipped data only, few frames, whole graph included."""

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

from mvpose_ros.cli import main

REPO = Path(__file__).resolve().parents[1]


def test_demo_json_is_sane_and_writes_the_report(tmp_path, capsys):
    pytest.importorskip("rclpy")
    out = tmp_path / "demo"
    assert main(["demo", "--frames", "12", "--json", "--out", str(out)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["frames"] == 12 and report["method"] == "rpsm" and report["seconds"] > 0
    methods = {m: v["mpjpe_mm"] for m, v in report["methods"].items()}
    assert set(methods) == {"triangulation", "psm", "rpsm"}
    assert all(math.isfinite(v) and 0 < v < 500 for v in methods.values())
    assert report["mpjpe_mm"] == methods["rpsm"]
    assert methods["rpsm"] <= methods["triangulation"]  # the corrupted 2D stage: RPSM is the robust one
    assert methods["rpsm"] <= methods["psm"]
    graph = report["graph"]
    assert graph["poses_out"] == graph["frames_in"] == 12 and graph["sets_dropped"] == 0
    assert math.isfinite(graph["latency_ms_median"]) and math.isfinite(graph["mpjpe_mm"])
    for name in ("report.md", "report.json", "per_joint.png", "rpsm_passes.png", "skeleton_3d.png", "overlay.png"):
        assert (out / name).is_file(), name
    assert cv2.imread(str(out / "overlay.png")) is not None
    assert "## MPJPE (mm) after RPSM pass t" in (out / "report.md").read_text()


def test_demo_prints_a_table_and_the_report_path(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "mvpose_ros.cli", "demo", "--frames", "4", "--no-graph", "--quiet",
                           "--out", str(tmp_path / "d")], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert [line.split()[0] for line in lines[2:5]] == ["triangulation", "psm", "rpsm"]
    assert lines[-1].endswith(str(tmp_path / "d" / "report.md"))
    assert "offline evaluation path" in (tmp_path / "d" / "report.md").read_text()


def test_demo_rejects_bad_options(capsys):
    assert main(["demo", "--frames", "1"]) == 2
    assert "--frames" in capsys.readouterr().err
