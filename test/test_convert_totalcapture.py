"""`mvpose convert totalcapture`: videos + calibration.cal + gt_skel_gbl_pos.txt, all written by the test.

Real H36M motion is re-expressed as Total Capture's 21 joints in its Y-up world in inches, the cameras are
written as a .cal in that world, and the videos show the motion rendered through the Z-up rig.
"""

from pathlib import Path

import cv2
import numpy as np
import pytest

from mvpose_ros.cli import main
from mvpose_ros.core.calibration.totalcapture import TOTALCAPTURE_Z_UP_FROM_Y_UP
from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.core.skeleton import H36M17
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.bag_reader import BagReader
from mvpose_ros.io.synthetic import SyntheticScene, load_motion
from mvpose_ros.io.totalcapture import INCH, convert_totalcapture, load_gt_positions

W, H, FRAMES = 64, 48, 6


def _look_at(centre, target=(0.0, 0.0, 1.0)) -> np.ndarray:
    """World-to-camera rotation (Z-up world) of a camera at ``centre`` looking at ``target``."""
    z = np.asarray(target) - np.asarray(centre)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


def _zup_rig() -> CameraRig:
    cams = []
    for i, centre in enumerate(([4.0, 0.5, 1.5], [-0.5, 4.0, 1.2], [-3.5, -2.0, 1.8])):
        R = _look_at(centre)
        cams.append(Camera(K=[[40.0, 0, 31.5], [0, 40.0, 23.5], [0, 0, 1]], R=R, t=-R @ np.array(centre),
                           width=W, height=H, dist=[0, 0, 0, 0, 0], dist_model="plumb_bob", name=f"cam{i + 1}"))
    return CameraRig(tuple(cams))


def _tc21_from_h36m(joints: np.ndarray) -> dict[str, np.ndarray]:
    j = {name: joints[..., H36M17.index(name), :] for name in H36M17.joint_names}
    spine, thorax = j["spine"], j["thorax"]
    out = {"Hips": j["pelvis"], "Spine": spine, "Spine1": spine + (thorax - spine) / 4,
           "Spine2": spine + (thorax - spine) / 2, "Spine3": spine + 3 * (thorax - spine) / 4,
           "Neck": thorax, "Head": j["neck_nose"]}
    for side, s in (("Right", "r"), ("Left", "l")):
        out.update({f"{side}Shoulder": (thorax + j[f"{s}_shoulder"]) / 2, f"{side}Arm": j[f"{s}_shoulder"],
                    f"{side}ForeArm": j[f"{s}_elbow"], f"{side}Hand": j[f"{s}_wrist"],
                    f"{side}UpLeg": j[f"{s}_hip"], f"{side}Leg": j[f"{s}_knee"], f"{side}Foot": j[f"{s}_ankle"]})
    return out


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tc")
    rig = _zup_rig()
    motion = load_motion("builtin")
    joints = motion.joints[:FRAMES + 2]  # ground truth is two rows longer than the videos
    # calibration.cal in Total Capture's Y-up world: x_cam = R_z (A x_y) + t, so R_y = R_z A.
    A = TOTALCAPTURE_Z_UP_FROM_Y_UP
    lines = [f"{len(rig)} 1"]
    for cam in rig:
        R_y = cam.R @ A
        intrinsics = " ".join(repr(float(cam.K[i, j])) for i, j in ((0, 0), (1, 1), (0, 2), (1, 2)))
        lines += [f"0 {H - 1} 0 {W - 1}", intrinsics, "0.0"]
        lines += [" ".join(repr(float(v)) for v in row) for row in R_y] + [" ".join(repr(float(v)) for v in cam.t)]
    (folder / "calibration.cal").write_text("\n".join(lines) + "\n")
    # gt_skel_gbl_pos.txt: header in a shuffled order, inches, Y up.
    tc = _tc21_from_h36m(joints)
    names = sorted(tc, reverse=True)
    yup_inches = np.stack([tc[n] @ A for n in names], axis=1) / INCH  # x_y = A^T x_z, row-vector form x_z @ A
    with open(folder / "gt_skel_gbl_pos.txt", "w") as f:
        f.write("\t".join(names) + "\n")
        np.savetxt(f, yup_inches.reshape(len(joints), -1), fmt="%.12f", delimiter="\t")
    scene = SyntheticScene(rig, motion)
    videos = []
    for v, cam in enumerate(rig):
        path = folder / f"TC_S1_acting1_{cam.name}.avi"
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 60.0, (W, H))
        if not writer.isOpened():
            pytest.skip("OpenCV here cannot write MJPG videos")
        for k in range(FRAMES):
            writer.write(cv2.cvtColor(scene.render(joints[k])[v], cv2.COLOR_RGB2BGR))
        writer.release()
        videos.append(path)
    return folder, videos, joints, rig


def test_gt_file_reads_as_metres_in_header_order(sequence):
    folder, _, joints, _ = sequence
    positions = load_gt_positions(folder / "gt_skel_gbl_pos.txt")
    assert positions.shape == (FRAMES + 2, 21, 3)
    hips_yup = positions[:, 0]
    np.testing.assert_allclose(hips_yup, joints[:, 0] @ TOTALCAPTURE_Z_UP_FROM_Y_UP, atol=1e-9)
    assert 0.8 < np.median(hips_yup[:, 1]) < 1.1  # pelvis height is on Y in the Y-up world


def test_converts_with_ground_truth_in_z_up_h36m(tmp_path, sequence):
    folder, videos, joints, rig = sequence
    out = tmp_path / "bag"
    code = main(["convert", "totalcapture", "--calibration", str(folder / "calibration.cal"),
                 "--videos", *map(str, videos), "--gt", str(folder / "gt_skel_gbl_pos.txt"),
                 "--gt-offset", "1", "--out", str(out), "--quiet"])
    assert code == 0
    with BagReader(out) as reader:
        frames = list(reader.frames())
        bag_rig = reader.rig
    assert len(frames) == FRAMES
    for got, want in zip(bag_rig, rig):  # the rig is back in the Z-up world it was made in
        np.testing.assert_allclose(got.R, want.R, atol=1e-9)
        np.testing.assert_allclose(got.center, want.center, atol=1e-9)
    head = H36M17.index("head")
    for k, frame in enumerate(frames):
        expected = joints[k + 1].copy()  # --gt-offset 1
        expected[head] = np.nan  # Total Capture has no head-top joint
        np.testing.assert_allclose(frame.joints_3d, expected, atol=1e-9)
        assert frame.images[0].shape == (H, W, 3)


def test_camera_subset_and_errors(tmp_path, sequence):
    folder, videos, _, _ = sequence
    cal = folder / "calibration.cal"
    count = convert_totalcapture(cal, [videos[2], videos[0]], None, tmp_path / "a", cameras=["cam3", "cam1"],
                                 max_frames=2)
    assert count == 2
    with BagReader(tmp_path / "a") as reader:
        assert reader.rig.names == ["cam3", "cam1"]
        assert all(f.joints_3d is None for f in reader.frames())
    with pytest.raises(MvposeError, match="no camera named 'cam9'"):
        convert_totalcapture(cal, videos[:1], None, tmp_path / "b", cameras=["cam9"])
    bad = Path(tmp_path / "gt.txt")
    bad.write_text("Hips Spine\n1 2 3 4 5 6\n")
    with pytest.raises(MvposeError, match="header lacks joint"):
        convert_totalcapture(cal, videos, bad, tmp_path / "c")


def test_sequence_labels_and_split_come_from_the_video_names(tmp_path, sequence, capsys):
    folder, videos, _, _ = sequence
    cal, gt = str(folder / "calibration.cal"), str(folder / "gt_skel_gbl_pos.txt")
    out = tmp_path / "bag"
    assert main(["convert", "totalcapture", "--calibration", cal, "--videos", *map(str, videos), "--gt", gt,
                 "--split", "train", "--out", str(out), "--quiet"]) == 0
    with BagReader(out) as reader:
        meta = next(reader.frames(images=False)).metadata
    assert (meta["subject"], meta["action"], meta["split"]) == ("S1", "acting1", "train")  # TC_S1_acting1_cam*
    assert main(["convert", "totalcapture", "--calibration", cal, "--videos", *map(str, videos), "--gt", gt,
                 "--split", "test", "--out", str(tmp_path / "refused"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "--split test: sequence S1 acting1" in err and "walking2, freestyle3, acting3" in err
    assert not (tmp_path / "refused").exists()
    # Metadata given by the caller wins over the names: S4 acting3 is a test sequence.
    count = convert_totalcapture(cal, videos, gt, tmp_path / "s4", metadata={"subject": "S4", "action": "acting3"},
                                 split="test", max_frames=2)
    assert count == 2
    with BagReader(tmp_path / "s4") as reader:
        meta = next(reader.frames(images=False)).metadata
    assert (meta["subject"], meta["action"], meta["split"]) == ("S4", "acting3", "test")
