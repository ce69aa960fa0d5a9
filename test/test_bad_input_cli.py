"""`mvpose` given bad input exits non-zero with one line on stderr, never a traceback.

Bad input: missing files, a file of another format, truncated files, NaN fields and
wrong shapes, unwritable outputs. Every case runs in-process through ``main`` (an
uncaught exception fails the test); a handful run once more as real processes
(``python -m mvpose_ros.cli``), all started together to keep the file fast.
"""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from mvpose_ros.cli import main

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fuzz_binary_files import RIG_YAML, make_bag, make_checkpoint, make_lift  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Bad (and a few good) input files in their true formats, written once."""
    d = tmp_path_factory.mktemp("bad")
    out = {"dir": d, "rig": RIG_YAML}
    out["truncated_rig"] = d / "truncated.yaml"
    out["truncated_rig"].write_text(RIG_YAML.read_text()[:700])
    nan = yaml.safe_load(RIG_YAML.read_text())
    nan["cameras"][1]["K"][0][0] = float("nan")
    out["nan_rig"] = d / "nan.yaml"
    out["nan_rig"].write_text(yaml.safe_dump(nan))
    shape = yaml.safe_load(RIG_YAML.read_text())
    shape["cameras"][0]["R_world_to_cam"] = shape["cameras"][0]["R_world_to_cam"][:2]
    out["shape_rig"] = d / "shape.yaml"
    out["shape_rig"].write_text(yaml.safe_dump(shape))
    out["binary_yaml"] = d / "binary.yaml"
    out["binary_yaml"].write_bytes(np.random.default_rng(0).integers(0, 256, 400, dtype=np.uint8).tobytes())
    out["png"] = d / "image.png"
    out["png"].write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(100))
    out["unknown_ext"] = d / "calib.dat"
    out["unknown_ext"].write_text("hello\n")
    out["blocker"] = d / "a_file"
    out["blocker"].write_text("not a folder\n")
    out["motion_shape"] = d / "motion_shape.npz"
    np.savez(out["motion_shape"], joints_3d_mm=np.zeros((5, 16, 3)))
    lift = make_lift(d)
    data = dict(np.load(lift))
    out["lift"] = lift
    out["lift_shape"] = d / "lift_shape.npz"
    np.savez(out["lift_shape"], **(data | {"keypoints_2d": data["keypoints_2d"][..., :1]}))
    out["lift_nan_K"] = d / "lift_nan_K.npz"
    K = data["K"].copy()
    K[0, 0, 0] = np.nan
    np.savez(out["lift_nan_K"], **(data | {"K": K}))
    out["lift_truncated"] = d / "lift_truncated.npz"
    out["lift_truncated"].write_bytes(lift.read_bytes()[:300])
    checkpoint = make_checkpoint(d)
    out["checkpoint_truncated"] = d / "truncated.pt"
    out["checkpoint_truncated"].write_bytes(checkpoint.read_bytes()[:500])
    out["bag"] = make_bag("sqlite3")(d)
    out["not_a_bag"] = d / "not_a_bag"
    out["not_a_bag"].mkdir()
    (out["not_a_bag"] / "metadata.yaml").write_text("rosbag2_bagfile_information: 3\n")
    out["garbage_video"] = d / "cam.mp4"
    out["garbage_video"].write_bytes(bytes(2000))
    return out


def _cases(f):
    """(label, argv) of bad invocations; ``{name}`` fields are paths from ``files``."""
    d = f["dir"]
    return [
        ("calib missing file", ["calib", "show", str(d / "missing.yaml")]),
        ("calib binary yaml", ["calib", "show", str(f["binary_yaml"])]),
        ("calib png as toml", ["calib", "show", str(f["png"]), "--input-format", "toml"]),
        ("calib png as qualisys", ["calib", "show", str(f["png"]), "--input-format", "qualisys"]),
        ("calib unknown extension", ["calib", "show", str(f["unknown_ext"])]),
        ("calib truncated", ["calib", "show", str(f["truncated_rig"])]),
        ("calib NaN field", ["calib", "show", str(f["nan_rig"])]),
        ("calib wrong shape", ["calib", "show", str(f["shape_rig"])]),
        ("calib folder without pose", ["calib", "show", str(d)]),
        ("calib unwritable output", ["calib", "convert", str(f["rig"]), "--out", str(f["blocker"] / "x.yaml")]),
        ("calib bad image size", ["calib", "show", str(f["rig"]), "--image-size", "nope"]),
        ("synthetic missing motion", ["convert", "synthetic", "--motion", str(d / "none.npz"), "--out",
                                      str(d / "o1")]),
        ("synthetic motion wrong shape", ["convert", "synthetic", "--motion", str(f["motion_shape"]), "--out",
                                          str(d / "o2")]),
        ("synthetic motion not npz", ["convert", "synthetic", "--motion", str(f["png"]), "--out", str(d / "o3")]),
        ("synthetic bad rig", ["convert", "synthetic", "--rig", str(f["nan_rig"]), "--out", str(d / "o4")]),
        ("synthetic out exists", ["convert", "synthetic", "--frames", "1", "--out", str(f["bag"])]),
        ("video missing", ["convert", "video", "--calibration", str(f["rig"]), "--videos", str(d / "a.mp4"),
                           "--out", str(d / "o5")]),
        ("video garbage", ["convert", "video", "--calibration", str(f["rig"]), "--videos",
                           *[str(f["garbage_video"])] * 4, "--out", str(d / "o6")]),
        ("h36m missing root", ["convert", "h36m", "--root", str(d / "noroot"), "--out", str(d / "o7")]),
        ("h36m truncated annotation", ["convert", "h36m", "--root", str(d), "--annotation",
                                       str(f["lift_truncated"]), "--out", str(d / "o8")]),
        ("totalcapture bad gt", ["convert", "totalcapture", "--calibration", str(f["png"]), "--videos",
                                 str(f["garbage_video"]), "--gt", str(f["png"]), "--out", str(d / "o9")]),
        ("priors missing motion", ["priors", "--motion", str(d / "none.npz"), "--out", str(d / "p.yaml")]),
        ("priors motion wrong shape", ["priors", "--motion", str(f["motion_shape"]), "--out", str(d / "p3.yaml")]),
        ("priors not a bag", ["priors", "--bag", str(f["not_a_bag"]), "--out", str(d / "p2.yaml")]),
        ("lift missing", ["lift", str(d / "none.npz"), "--out", str(d / "l1.npz")]),
        ("lift truncated", ["lift", str(f["lift_truncated"]), "--method", "triangulate", "--out",
                            str(d / "l2.npz")]),
        ("lift wrong shape", ["lift", str(f["lift_shape"]), "--method", "triangulate", "--out", str(d / "l3.npz")]),
        ("lift NaN K", ["lift", str(f["lift_nan_K"]), "--method", "triangulate", "--out", str(d / "l4.npz")]),
        ("lift not npz", ["lift", str(f["png"]), "--out", str(d / "l5.npz")]),
        ("lift missing calibration", ["lift", str(f["lift"]), "--calibration", str(d / "none.yaml"), "--out",
                                      str(d / "l6.npz")]),
        ("lift unwritable output", ["lift", str(f["lift"]), "--method", "triangulate", "--out",
                                    str(f["blocker"] / "x.npz")]),
        ("import missing", ["import-checkpoint", str(d / "none.pth"), str(d / "c1.pt")]),
        ("import truncated", ["import-checkpoint", str(f["checkpoint_truncated"]), str(d / "c2.pt")]),
        ("import text file", ["import-checkpoint", str(f["unknown_ext"]), str(d / "c3.pt")]),
        ("eval missing bag", ["eval", "--dataset", "generic", str(d / "nobag")]),
        ("eval not a bag", ["eval", "--dataset", "generic", str(f["not_a_bag"])]),
    ]


def _check_one_line(label, code, err):
    lines = [line for line in err.splitlines() if line.strip()]
    assert code != 0, f"{label}: exit code 0"
    assert "Traceback" not in err, f"{label}: traceback\n{err}"
    assert lines, f"{label}: nothing on stderr"
    assert len([line for line in lines if "error" in line.lower()]) == 1, f"{label}: stderr is\n{err}"


def test_bad_input_gives_one_line_and_a_non_zero_exit(files, capfd):
    failures = []
    for label, argv in _cases(files):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse usage errors: exit 2 with usage + one error line
            code = exc.code
        except Exception as exc:  # noqa: BLE001 - this is the bug being tested for
            failures.append(f"{label}: {type(exc).__name__}: {exc}")
            capfd.readouterr()
            continue
        err = capfd.readouterr().err
        try:
            _check_one_line(label, code, err)
        except AssertionError as exc:
            failures.append(str(exc))
    assert not failures, "\n".join(failures)


def test_bad_input_through_real_processes(files):
    chosen = {"calib NaN field", "lift truncated", "import truncated", "synthetic motion wrong shape",
              "eval not a bag"}
    cases = [(label, argv) for label, argv in _cases(files) if label in chosen]
    assert len(cases) == len(chosen)
    procs = [(label, subprocess.Popen([sys.executable, "-m", "mvpose_ros.cli", *argv], cwd=REPO, text=True,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE)) for label, argv in cases]
    for label, proc in procs:
        _, err = proc.communicate(timeout=120)
        _check_one_line(label, proc.returncode, err)
        assert proc.returncode == 2, f"{label}: exit code {proc.returncode}, expected 2"


def test_lift_given_an_empty_file(files, capfd):
    empty = files["dir"] / "empty.npz"
    empty.write_bytes(b"")
    code = main(["lift", str(empty), "--method", "triangulate", "--out", str(files["dir"] / "l7.npz")])
    _check_one_line("lift empty file", code, capfd.readouterr().err)
