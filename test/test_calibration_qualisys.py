"""Qualisys .qca.txt reader on the real Pose2Sim calibration and its real videos."""

import xml.etree.ElementTree as ET
from dataclasses import replace

import cv2
import numpy as np
import pytest

from mvpose_ros.core.calibration import load_rig, load_shipped_rig
from mvpose_ros.core.calibration.qualisys import load_qualisys
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.errors import MvposeError

#: Hand-picked in frame 0 of each video: the centre of the open top of the two black pegs that
#: stand on the force-plate platform (static objects, so camera time offsets do not matter).
#: Picked by eye on crops enlarged 4-12x with a 10-px grid drawn on them (/tmp PNGs viewed with
#: the file viewer); estimated picking error ~2 px. "+y" is the peg on the world +Y side of the
#: platform corner at the world origin, "-y" the one on the -Y side.
PEG_PIXELS = {
    "cam01": {"+y": (948.0, 1425.0), "-y": (669.0, 1521.0)},
    "cam02": {"+y": (631.0, 1344.0), "-y": (273.5, 1316.5)},
    "cam03": {"+y": (61.5, 1058.5), "-y": (261.0, 969.5)},
    "cam04": {"+y": (609.0, 922.0), "-y": (830.0, 859.0)},
}
#: Reprojection tolerance into the held-out views. Measured: cam03 22-24 px, cam04 6-9 px
#: (the calibration's own accuracy: the shared README reports a 17.8 px median over 4 views).
TOLERANCE_PX = 30.0


@pytest.fixture(scope="module")
def video_dir(shared_dir):
    return shared_dir / "data/video/pose2sim_single"


@pytest.fixture(scope="module")
def rig(video_dir) -> CameraRig:
    return load_rig(video_dir / "Calib.qca.txt")


def closest_point(rays_a, rays_b) -> np.ndarray:
    """Midpoint of the shortest segment between two rays (origin, unit direction)."""
    (o1, d1), (o2, d2) = rays_a, rays_b
    A = np.array([[d1 @ d1, -d1 @ d2], [d1 @ d2, -d2 @ d2]])
    s, u = np.linalg.solve(A, [(o2 - o1) @ d1, (o2 - o1) @ d2])
    return (o1 + s * d1 + o2 + u * d2) / 2


def test_reads_the_documented_convention(rig, video_dir):
    root = ET.parse(video_dir / "Calib.qca.txt").getroot()
    assert rig.names == ["cam01", "cam02", "cam03", "cam04"]
    for element, camera in zip(root.iter("camera"), rig):
        tr, k = element.find("transform").attrib, element.find("intrinsic").attrib
        M = np.array([[float(tr[f"r{i}{j}"]) for j in (1, 2, 3)] for i in (1, 2, 3)])
        np.testing.assert_allclose(camera.R, np.diag([1, -1, -1]) @ M, atol=1e-12)
        np.testing.assert_allclose(camera.center, [float(tr[a]) / 1000 for a in "xyz"], atol=1e-9)
        keys = ("focalLengthU", "focalLengthV", "centerPointU", "centerPointV")
        fx, fy, cx, cy = (float(k[key]) / 64 for key in keys)
        np.testing.assert_allclose(camera.K[[0, 1, 0, 1], [0, 1, 2, 2]], [fx, fy, cx, cy])
        assert camera.dist_model == "plumb_bob"
        assert camera.dist[0] == float(k["radialDistortion1"]) and camera.dist[3] == float(k["tangentalDistortion2"])
        # Every camera looks at the capture volume: the world origin is in the image, in front.
        uv, depth = camera.project(np.zeros(3), return_depth=True)
        assert depth > 2.0 and camera.in_image(uv)


def test_image_sizes_against_the_videos(rig, video_dir):
    video = {}
    for camera in rig:
        capture = cv2.VideoCapture(str(video_dir / f"{camera.name}.mp4"))
        video[camera.name] = (int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)), int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        capture.release()
    # fov_video says 1088x1920 (portrait) for all four; cam03/cam04 are encoded at that size,
    # cam01/cam02 are 8 columns narrower (1080 wide: cropped, since K fits them unchanged, see below).
    assert {c.name: (c.width, c.height) for c in rig} == dict.fromkeys(rig.names, (1088, 1920))
    assert video == {"cam01": (1080, 1920), "cam02": (1080, 1920), "cam03": (1088, 1920), "cam04": (1088, 1920)}
    shipped = load_shipped_rig("pose2sim_single")
    assert {c.name: (c.width, c.height) for c in shipped} == video
    for a, b in zip(shipped, rig):  # R comes from an SVD, whose last bits depend on the CPU's LAPACK kernels
        assert np.array_equal(a.K, b.K) and np.allclose(a.R, b.R, rtol=0, atol=1e-12) and np.array_equal(a.dist, b.dist)


def test_triangulated_pegs_reproject_into_held_out_views(rig):
    """Acceptance (b): triangulate from cam01+cam02, check in cam03 and cam04 against hand-picked pixels."""
    errors = {}
    for peg in ("+y", "-y"):
        rays = [rig[name].rays(np.array(PEG_PIXELS[name][peg])) for name in ("cam01", "cam02")]
        point = closest_point(*rays)
        assert 0.15 < point[2] < 0.3  # pegs stand ~20 cm above the platform top (world z = 0)
        for name in ("cam03", "cam04"):
            errors[name, peg] = float(np.linalg.norm(rig[name].project(point) - PEG_PIXELS[name][peg]))
    assert max(errors.values()) < TOLERANCE_PX, errors
    # The two pegs sit symmetrically about the world X axis, ~0.63 m apart.
    pegs = [closest_point(*[rig[n].rays(np.array(PEG_PIXELS[n][p])) for n in ("cam01", "cam02")]) for p in ("+y", "-y")]
    assert abs(pegs[0][1] + pegs[1][1]) < 0.03 and 0.55 < pegs[0][1] - pegs[1][1] < 0.7
    # The other reading of r_ij (M transposed) misses by far more than the tolerance.
    flip = np.diag([1.0, -1.0, -1.0])

    def transposed(camera):
        R = flip @ (flip @ camera.R).T
        return replace(camera, R=R, t=-R @ camera.center)

    wrong = CameraRig(tuple(transposed(c) for c in rig))
    point = closest_point(*[wrong[n].rays(np.array(PEG_PIXELS[n]["+y"])) for n in ("cam01", "cam02")])
    miss = np.linalg.norm(wrong["cam04"].project(point) - PEG_PIXELS["cam04"]["+y"])
    assert not miss < 5 * TOLERANCE_PX


def write_qca(tmp_path, text: str):
    path = tmp_path / "Calib.qca.txt"
    path.write_text(text)
    return path


def test_errors_and_options(video_dir, tmp_path):
    original = (video_dir / "Calib.qca.txt").read_text()
    with pytest.raises(MvposeError, match="not valid XML"):
        load_qualisys(write_qca(tmp_path, original[:1500]))
    with pytest.raises(MvposeError, match=r"camera 'cam02'.*<transform> has no attribute 'r23'"):
        load_qualisys(write_qca(tmp_path, original.replace('r23="0.9489198834051846" ', "", 1)))
    with pytest.raises(MvposeError, match=r"camera 'cam01'.*focalLengthU.*not a number"):
        load_qualisys(write_qca(tmp_path, original.replace('focalLengthU="107599.671875"', 'focalLengthU="abc"')))
    with pytest.raises(MvposeError, match=r"camera 'cam01'.*not a rotation"):
        load_qualisys(write_qca(tmp_path, original.replace('r11="0.5536380477336265"', 'r11="0.6"')))
    with pytest.raises(MvposeError, match=r"camera 'cam03'.*viewrotation"):
        load_qualisys(write_qca(tmp_path, original.replace('serial="cam03" viewrotation="0"',
                                                           'serial="cam03" viewrotation="90"')))
    with pytest.raises(MvposeError, match="root element is <calib>"):
        load_qualisys(write_qca(tmp_path, "<calib><cameras/></calib>"))
    inactive = original.replace('active="1" avg-residual="0.444749"', 'active="0" avg-residual="0.444749"')
    assert load_qualisys(write_qca(tmp_path, inactive)).names == ["cam01", "cam03", "cam04"]
    assert len(load_qualisys(write_qca(tmp_path, inactive), include_inactive=True)) == 4
    # A crop window (fov_video offsets) moves the principal point and shrinks the image.
    cropped = original.replace('<fov_video bottom="1919" left="0" right="1087" top="0"/>',
                               '<fov_video bottom="1819" left="40" right="1047" top="100"/>', 1)
    full, crop = load_qualisys(write_qca(tmp_path, original))[0], load_qualisys(write_qca(tmp_path, cropped))[0]
    assert (crop.width, crop.height) == (1008, 1720)
    np.testing.assert_allclose(crop.K[:2, 2], full.K[:2, 2] - [40, 100])
