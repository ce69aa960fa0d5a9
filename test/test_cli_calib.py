"""`mvpose calib convert` and `mvpose calib show`."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

from mvpose_ros.cli import main
from mvpose_ros.core.calibration import load_rig, load_shipped_rig, shipped_rig_path

REPO_ROOT = Path(__file__).resolve().parents[1]


def _same_tree(a, b, atol: float) -> bool:
    """YAML trees equal, floats within ``atol``."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same_tree(a[k], b[k], atol) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same_tree(x, y, atol) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return abs(a - b) <= atol
    return type(a) is type(b) and a == b


def assert_same_rig_file(path: Path, expected: Path, atol: float) -> None:
    """The same comment header and YAML tree as ``expected``, numbers within ``atol``."""
    text, want = path.read_text(), expected.read_text()
    comments = [line for line in text.splitlines() if line.startswith("#")]
    assert comments == [line for line in want.splitlines() if line.startswith("#")]
    assert _same_tree(yaml.safe_load(text), yaml.safe_load(want), atol)


def test_convert_h36m_reproduces_the_shipped_rig(shared_dir, tmp_path, capsys):
    out = tmp_path / "S9.yaml"
    assert main(["calib", "convert", str(shared_dir / "data/cameras/h36m_cameras.json"), "--subject", "S9",
                 "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    # Byte-identical to the shipped file: the shipped rigs are regenerated exactly by this command.
    assert out.read_text() == shipped_rig_path("h36m_S9").read_text()


def test_convert_qualisys_with_video_sizes_reproduces_shipped_rig(shared_dir, tmp_path):
    out = tmp_path / "p2s.yaml"
    qca = shared_dir / "data/video/pose2sim_single/Calib.qca.txt"
    assert main(["calib", "convert", str(qca), "--image-size", "cam01=1080x1920", "--image-size", "cam02=1080x1920",
                 "--out", str(out)]) == 0
    # The rotations come from an SVD, whose last bits depend on the CPU's LAPACK kernels: equal within 1e-12.
    assert_same_rig_file(out, shipped_rig_path("pose2sim_single"), atol=1e-12)


def test_convert_between_formats(tmp_path):
    rig_path = str(shipped_rig_path("pose2sim_single"))
    assert main(["calib", "convert", rig_path, "--out", str(tmp_path / "c.toml")]) == 0
    assert main(["calib", "convert", rig_path, "--out", str(tmp_path / "infos"), "--format", "camera_info"]) == 0
    assert sorted(p.name for p in (tmp_path / "infos").iterdir()) == [f"cam0{i}.yaml" for i in range(1, 5)]
    # camera_info back to a rig needs the poses: --pose.
    assert main(["calib", "convert", str(tmp_path / "infos" / "cam02.yaml"), "--pose", rig_path,
                 "--out", str(tmp_path / "cam02_rig.yaml")]) == 0
    single = load_rig(tmp_path / "cam02_rig.yaml")
    assert single.names == ["cam02"]
    assert np.array_equal(single[0].R, load_shipped_rig("pose2sim_single")["cam02"].R)
    toml_rig = load_rig(tmp_path / "c.toml")
    shipped = load_shipped_rig("pose2sim_single")
    np.testing.assert_allclose(toml_rig["cam04"].center, shipped["cam04"].center, atol=1e-12)


def test_show_table_and_json(capsys):
    assert main(["calib", "show", str(shipped_rig_path("h36m_S11"))]) == 0
    table = capsys.readouterr().out
    assert "4 camera(s)" in table and "54138969" in table and "1000x1002 px" in table
    assert "fx 1145.05" in table
    assert main(["calib", "show", str(shipped_rig_path("h36m_S11")), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    cameras = data["cameras"]
    assert [c["name"] for c in cameras] == ["54138969", "55011271", "58860488", "60457274"]
    rig = load_shipped_rig("h36m_S11")
    for summary, camera in zip(cameras, rig):
        np.testing.assert_allclose(summary["centre_world_m"], camera.center)
        assert (summary["width"], summary["height"]) == (camera.width, camera.height)
        # Every H36M camera looks towards the capture area: optical axis against its centre's bearing.
        assert np.dot(summary["optical_axis_world"], camera.center) < 0


def test_user_errors_exit_2_with_one_line(tmp_path, capsys):
    rig_path = str(shipped_rig_path("h36m_S9"))
    cases = [
        ["calib", "show", str(tmp_path / "missing.cal")],
        ["calib", "show", rig_path, "--subject", "S9"],
        ["calib", "show", rig_path, "--image-size", "cam01=wide"],
        ["calib", "convert", rig_path, "--out", str(tmp_path / "x.json")],
        ["calib", "convert", rig_path, "--out", str(tmp_path / "x.toml")],  # h36m distortion cannot go to TOML
    ]
    for argv in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith("mvpose calib: error: ") and "\n" not in err, err


def test_runs_as_a_subprocess(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "mvpose_ros.cli", "calib", "show", str(shipped_rig_path("pose2sim_single")), "--json"],
        capture_output=True, text=True, cwd=REPO_ROOT, timeout=180,
    )
    assert result.returncode == 0, result.stderr
    assert [c["width"] for c in json.loads(result.stdout)["cameras"]] == [1080, 1080, 1088, 1088]
    bad = subprocess.run([sys.executable, "-m", "mvpose_ros.cli", "calib", "show", str(tmp_path / "none.toml")],
                         capture_output=True, text=True, cwd=REPO_ROOT, timeout=180)
    assert bad.returncode == 2 and "does not exist" in bad.stderr and "Traceback" not in bad.stderr
