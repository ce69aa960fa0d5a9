"""Reports: markdown tables in the paper's layouts, JSON, PNG plots, and `mvpose eval` end to end."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from mvpose_ros.cli import main
from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.evaluation.methods import H36M_COLUMNS
from mvpose_ros.core.evaluation.report import draw_overlay, markdown
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.synthetic import SyntheticScene, load_motion, write_synthetic_bag

REPO = __import__("pathlib").Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bag_dir(tmp_path_factory):
    """Two small H36M-named bags and one Total-Capture-named bag (names only in the bag folder name)."""
    root = tmp_path_factory.mktemp("report_bags")
    scene = SyntheticScene(load_shipped_rig("h36m_S9").scaled(0.12), load_motion("builtin"))
    write_synthetic_bag(root / "h36m" / "a", scene, num_frames=4, stride=11, metadata={"action": "Greeting 1"})
    write_synthetic_bag(root / "h36m" / "b", scene, num_frames=4, stride=11, start=200,
                        metadata={"action": "SittingDown 2"})
    write_synthetic_bag(root / "tc" / "s4_acting3", scene, num_frames=4, stride=11,
                        metadata={"subject": "", "action": ""})
    return root


def _eval(args, capsys):
    assert main(["eval", "--quiet", "--json", *args]) == 0
    return json.loads(capsys.readouterr().out)


def test_eval_h36m_writes_table1_report(bag_dir, tmp_path, capsys):
    out = tmp_path / "report"
    s = _eval(["--dataset", "h36m", str(bag_dir / "h36m"), "--corruption", "realistic", "--out", str(out)], capsys)
    assert s["frames"] == 8 and len(s["bags"]) == 2
    for method in ("triangulation", "psm", "rpsm"):
        row = s["table1_mm"][method]
        assert list(row) == list(H36M_COLUMNS) + ["Average"]
        assert row["Greet"] > 0 and row["SittingDown"] > 0 and row["Sitting"] is None
    report = json.loads((out / "report.json").read_text())
    assert report["table1_mm"] == s["table1_mm"]
    text = (out / "report.md").read_text()
    header = next(line for line in text.splitlines() if line.startswith("| Method | Direction"))
    assert header == "| Method | " + " | ".join(H36M_COLUMNS) + " | Average |"
    assert "| t | 0 | 1 | 3 | 5 | 10 |" in text
    assert "| Shoulder | Elbow | Wrist | Hip | Knee | Ankle |" in text
    for name in ("per_joint", "rpsm_passes", "per_action", "skeleton_3d", "overlay"):
        image = cv2.imread(str(out / f"{name}.png"))
        assert image is not None and min(image.shape[:2]) > 100, name
        assert f"({name}.png)" in text


def test_eval_totalcapture_reads_labels_from_the_bag_name(bag_dir, capsys):
    s = _eval(["--dataset", "totalcapture", str(bag_dir / "tc"), "--method", "triangulate"], capsys)
    table = s["totalcapture_mm"]["triangulation"]
    assert table["S4,5"]["A3"] == pytest.approx(table["Mean"]) and table["S4,5"]["A3"] < 1.0
    assert table["S1,2,3"] == {"W2": None, "FS3": None, "A3": None}
    text = markdown(s)
    assert "| Method | S1,2,3 W2 | S1,2,3 FS3 | S1,2,3 A3 | S4,5 W2 | S4,5 FS3 | S4,5 A3 | Mean |" in text
    assert s["passes_mm"] == {}  # triangulation only: no RPSM pass table


def test_eval_errors_exit_2(tmp_path, capsys):
    assert main(["eval", "--dataset", "h36m", str(tmp_path / "missing")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["eval", "--dataset", "h36m", str(tmp_path)]) == 2
    assert "no bag" in capsys.readouterr().err


def test_eval_runs_as_a_module(bag_dir):
    proc = subprocess.run([sys.executable, "-m", "mvpose_ros.cli", "eval", "--dataset", "generic",
                           str(bag_dir / "h36m" / "a"), "--method", "psm", "--passes", "0"],
                          capture_output=True, text=True, cwd=REPO, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[0].split() == ["method", "MPJPE", "(mm)", "frames/s"]
    assert proc.stdout.splitlines()[1].split()[0] == "psm"
    assert "eval: 4 frames from 1 bag(s)" in proc.stderr


def test_overlay_draws_the_reprojection_where_the_camera_sees_it():
    camera = load_shipped_rig("h36m_S9")[0].scaled(0.2)
    joints = load_motion("builtin").joints[50]
    image = np.zeros((camera.height, camera.width, 3), np.uint8)
    overlay = draw_overlay(image, camera, joints, joints + 0.5)
    green = np.all(overlay == (60, 230, 60), axis=-1)
    magenta = np.all(overlay == (230, 60, 230), axis=-1)
    assert green.sum() > 200 and magenta.sum() > 50
    assert max(overlay.shape[:2]) >= 400
    with pytest.raises(MvposeError, match="does not match"):
        draw_overlay(image[:10], camera, joints, joints)
