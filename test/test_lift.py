import json
import subprocess
import sys

import numpy as np
import pytest

from mvpose_ros.cli import main
from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.core.heatmaps.maps import apply_affine, crop_affine, invert_affine, render_gaussians
from mvpose_ros.core.pose3d.lift import LiftOptions, lift, lift_input
from mvpose_ros.core.pose3d.limb_priors import LimbPriors
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.synthetic import load_motion

FRAMES = 10


@pytest.fixture(scope="module")
def scene():
    """The shipped real H36M S9 cameras, their distortion in OpenCV order (as `mvpose lift` takes it), and
    the shipped real S11 walking motion."""
    shipped = load_shipped_rig("h36m_S9")
    rig = CameraRig(tuple(
        Camera(K=c.K, R=c.R, t=c.t, width=c.width, height=c.height, dist=c.dist[[0, 1, 3, 4, 2]],
               dist_model="plumb_bob", name=c.name) for c in shipped))  # h36m k1 k2 k3 p1 p2 -> k1 k2 p1 p2 k3
    poses = load_motion("builtin").joints[::37][:FRAMES]
    keypoints = np.moveaxis(rig.project(poses), 0, 1)  # (F, V, J, 2)
    fields = {
        "keypoints_2d": keypoints,
        "K": np.stack([c.K for c in rig]), "dist": np.stack([c.dist for c in rig]),
        "R": np.stack([c.R for c in rig]), "t": np.stack([c.t for c in rig]) * 1000.0,
        "image_sizes": np.array([[c.width, c.height] for c in rig]),
        "keypoints_3d_gt": poses * 1000.0, "world_unit": np.array("mm"),
    }
    return rig, poses, fields


def _write(path, **fields):
    np.savez(path, **fields)
    return str(path)


def _lift_json(capsys, path, out, *extra):
    assert main(["lift", path, "--out", str(out), "--json", *extra]) == 0
    return json.loads(capsys.readouterr().out)


def test_three_methods_on_real_cameras_and_motion(scene, tmp_path, capsys):
    rig, poses, fields = scene
    path = _write(tmp_path / "in.npz", **fields)
    methods = ("triangulate", "psm", "rpsm")
    reports = {m: _lift_json(capsys, path, tmp_path / f"{m}.npz", "--method", m) for m in methods}
    for method, report in reports.items():
        assert report["frames"] == FRAMES and report["frames_per_second"] > 0 and report["seconds"] > 0
        names = ["pelvis", "r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle", "spine", "thorax",
                 "neck_nose", "head", "l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist"]
        assert list(report["mpjpe_mm_per_joint"]) == names
        out = np.load(tmp_path / f"{method}.npz", allow_pickle=False)
        assert out["keypoints_3d"].shape == (FRAMES, 17, 3) and out["scores"].shape == (FRAMES, 17)
        assert str(out["world_unit"]) == "mm" and list(out["joint_names"]) == names
        recomputed = np.linalg.norm(out["keypoints_3d"] - fields["keypoints_3d_gt"], axis=-1).mean()
        assert report["mpjpe_mm"] == pytest.approx(recomputed, abs=1e-2)
    assert reports["triangulate"]["mpjpe_mm"] < 0.5  # exact keypoints, same camera model
    assert reports["rpsm"]["mpjpe_mm"] < 10.0 < reports["psm"]["mpjpe_mm"] < 90.0


def test_units_projections_and_heatmap_inputs_agree(scene, tmp_path):
    rig, poses, fields = scene
    metres = dict(fields, t=fields["t"] / 1000.0, keypoints_3d_gt=poses, world_unit=np.array("m"))
    options = LiftOptions(method="psm")
    priors = LimbPriors.default()
    in_mm = lift(lift_input(fields), options, priors)
    in_m = lift(lift_input(metres), options, priors)
    np.testing.assert_allclose(in_mm.keypoints_3d, in_m.keypoints_3d, atol=1e-6)
    # Linear cameras: projections in mm, shared or per frame, give the DLT of the same pixels.
    pinhole = CameraRig(tuple(Camera(K=c.K, R=c.R, t=c.t, width=c.width, height=c.height, name=c.name) for c in rig))
    keypoints = np.moveaxis(pinhole.project(poses), 0, 1)
    P_mm = np.stack([c.K @ np.hstack([c.R, 1000 * c.t[:, None]]) for c in pinhole])
    for P in (P_mm, np.broadcast_to(P_mm, (FRAMES,) + P_mm.shape)):
        inp = lift_input({"keypoints_2d": keypoints, "projections": P, "world_unit": np.array("mm")})
        tri = lift(inp, LiftOptions(method="triangulate"), None)
        np.testing.assert_allclose(tri.keypoints_3d, poses, atol=1e-6)
    # Heatmaps with their heatmap -> image affines.
    uv = np.moveaxis(rig.project(poses), 0, 1)
    to_heatmap = crop_affine(uv.mean(axis=2), 600.0, (64, 64))
    maps = render_gaussians(apply_affine(to_heatmap, uv), 64, 64, sigma=2.0)
    heat = {k: v for k, v in metres.items() if k != "keypoints_2d"}
    inp = lift_input(dict(heat, heatmaps=maps, heatmap_to_image=invert_affine(to_heatmap)))
    for method, bound in (("triangulate", 0.002), ("rpsm", 0.01)):
        result = lift(inp, LiftOptions(method=method), priors)
        assert np.linalg.norm(result.keypoints_3d - poses, axis=-1).mean() < bound


def test_missing_views_per_frame(scene, tmp_path, capsys):
    rig, poses, fields = scene
    keypoints = fields["keypoints_2d"].copy()
    keypoints[0, 2] = np.nan  # frame 0: three views
    keypoints[1, 1:] = np.nan  # frame 1: one view -> NaN
    keypoints[2, :2, 13] = np.nan  # frame 2: left wrist in two views only
    path = _write(tmp_path / "in.npz", **dict(fields, keypoints_2d=keypoints))
    for method in ("triangulate", "rpsm"):
        _lift_json(capsys, path, tmp_path / "out.npz", "--method", method, "--iterations", "4")
        out = np.load(tmp_path / "out.npz")["keypoints_3d"] / 1000.0
        assert np.all(np.isnan(out[1]))
        errors = np.linalg.norm(out[[0, 2]] - poses[[0, 2]], axis=-1)
        assert np.all(errors < 0.05)


def test_a_nan_projection_or_zero_confidence_leaves_that_view_out_for_that_frame(scene, tmp_path, capsys):
    rig, poses, fields = scene
    pinhole = CameraRig(tuple(Camera(K=c.K, R=c.R, t=c.t, width=c.width, height=c.height, name=c.name) for c in rig))
    keypoints = np.moveaxis(pinhole.project(poses), 0, 1)
    P = np.stack([c.K @ np.hstack([c.R, 1000 * c.t[:, None]]) for c in pinhole])
    P = np.broadcast_to(P, (FRAMES,) + P.shape).copy()
    P[0, 1] = np.nan  # frame 0: camera 1 has no calibration / detection
    P[1, 2:] = np.nan  # frame 1: two views left
    keypoints[1, 0, 13] = np.nan  # ... and one of them misses the left wrist: a joint seen by one view
    confidences = np.ones(keypoints.shape[:3])
    confidences[2, 3] = 0.0  # frame 2: view 3 out by its confidence
    keypoints[2, 3] = 1e5
    path = _write(tmp_path / "in.npz", keypoints_2d=keypoints, confidences=confidences, projections=P,
                  world_unit=np.array("mm"), keypoints_3d_gt=poses * 1000.0)
    for method in ("triangulate", "rpsm"):
        report = _lift_json(capsys, path, tmp_path / "out.npz", "--method", method, "--iterations", "4")
        out = np.load(tmp_path / "out.npz")
        joints, std = out["keypoints_3d"] / 1000.0, out["keypoints_3d_std"]
        assert std.shape == (FRAMES, 17) and report["mpjpe_mm_median"] <= report["mpjpe_mm"] + 1e-9
        errors = np.linalg.norm(joints - poses, axis=-1)
        assert np.all(errors[[0, 2]] < 0.01) and np.nanmax(np.delete(errors[1], 13)) < 0.01
        if method == "rpsm":  # the wrist seen by one view: placed by its ray and its limb, with a larger std
            assert np.all(np.isfinite(joints[1, 13])) and errors[1, 13] < 0.05
            assert std[1, 13] > std[1, 12] and np.all(np.isfinite(std)) and np.all(std < 500)


def test_limb_prior_file_and_subject(scene, tmp_path, capsys, shared_dir):
    rig, poses, fields = scene
    path = _write(tmp_path / "in.npz", **fields)
    prior_file = tmp_path / "priors.yaml"
    LimbPriors.from_poses(poses).save(prior_file)
    own = _lift_json(capsys, path, tmp_path / "a.npz", "--limb-prior", str(prior_file), "--bins", "12")
    bones = str(shared_dir / "data/cameras/h36m_bone_lengths.json")
    s1 = _lift_json(capsys, path, tmp_path / "b.npz", "--limb-prior", bones, "--subject", "S1", "--bins", "12")
    assert own["mpjpe_mm"] < 15.0 and s1["mpjpe_mm"] < 15.0
    assert main(["lift", path, "--out", str(tmp_path / "c.npz"), "--subject", "S99"]) == 2
    assert "S99" in capsys.readouterr().err


@pytest.mark.parametrize("change, field", [
    ({"K": None, "R": None, "t": None, "dist": None}, "projections"),
    ({"confidences": np.ones((3, 4, 17))}, "confidences"),
    ({"R": np.ones((4, 3, 3))}, "R"),
    ({"keypoints_3d_gt": np.zeros((FRAMES, 16, 3))}, "keypoints_3d_gt"),
    ({"world_unit": np.array("inch")}, "world_unit"),
    ({"keypoints_2d": None}, "keypoints_2d"),
    ({"t": None}, "'t'"),
    ({"joint_names": np.array(["a"] * 17)}, "joint_names"),
])
def test_bad_input_names_the_field_without_a_traceback(scene, tmp_path, capsys, change, field):
    rig, poses, fields = scene
    bad = {k: v for k, v in dict(fields, **change).items() if v is not None}
    path = _write(tmp_path / "bad.npz", **bad)
    assert main(["lift", path, "--out", str(tmp_path / "o.npz")]) == 2
    err = capsys.readouterr().err
    assert field in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_one_view_pickles_and_non_npz_files_are_refused(scene, tmp_path, capsys):
    rig, poses, fields = scene
    one = dict(fields, keypoints_2d=fields["keypoints_2d"][:, :1])
    assert main(["lift", _write(tmp_path / "one.npz", **one), "--out", str(tmp_path / "o.npz")]) == 2
    assert "at least 2 views" in capsys.readouterr().err
    pickled = dict(fields, confidences=np.array([{"a": 1}], dtype=object))
    assert main(["lift", _write(tmp_path / "p.npz", **pickled), "--out", str(tmp_path / "o.npz")]) == 2
    assert "'confidences'" in capsys.readouterr().err
    text = tmp_path / "not.npz"
    text.write_text("not an archive")
    assert main(["lift", str(text), "--out", str(tmp_path / "o.npz")]) == 2
    assert "not.npz" in capsys.readouterr().err
    with pytest.raises(MvposeError, match="method"):
        lift(lift_input(fields), LiftOptions(method="dlt"), None)


def test_cli_in_a_subprocess(scene, tmp_path):
    rig, poses, fields = scene
    path = _write(tmp_path / "in.npz", **fields)
    done = subprocess.run([sys.executable, "-m", "mvpose_ros.cli", "lift", path, "--method", "rpsm", "--iterations",
                           "3", "--out", str(tmp_path / "out.npz"), "--json"], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["frames"] == FRAMES and report["mpjpe_mm"] < 30.0


def test_calibration_file_replaces_the_camera_fields(scene, tmp_path, capsys):
    from mvpose_ros.core.calibration import save_rig

    rig, poses, fields = scene
    save_rig(rig, tmp_path / "rig.yaml")
    bare = {k: fields[k] for k in ("keypoints_2d", "keypoints_3d_gt", "world_unit")}
    path = _write(tmp_path / "in.npz", **bare)
    report = _lift_json(capsys, path, tmp_path / "out.npz", "--method", "triangulate",
                        "--calibration", str(tmp_path / "rig.yaml"))
    assert report["mpjpe_mm"] < 0.5
    assert main(["lift", path, "--out", str(tmp_path / "o.npz")]) == 2
    assert "no cameras" in capsys.readouterr().err
