"""Total Capture calibration.cal: written here in the dataset's text layout from known cameras."""

import numpy as np
import pytest

from mvpose_ros.core.calibration import load_rig
from mvpose_ros.core.calibration.totalcapture import TOTALCAPTURE_Z_UP_FROM_Y_UP, load_totalcapture
from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.errors import MvposeError


def look_at_y_up(centre: np.ndarray, target: np.ndarray) -> np.ndarray:
    """World->camera rotation for an upright camera in a Y-up world (optical z forward, y down)."""
    z = (target - centre) / np.linalg.norm(target - centre)
    x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


def studio_rig(seed: int = 3) -> CameraRig:
    """Eight 1920x1080 cameras on a 4.5 m circle, 1.5-2.5 m up, aimed at the capture volume (Y up)."""
    rng = np.random.default_rng(seed)
    cameras = []
    for i, angle in enumerate(np.linspace(0, 2 * np.pi, 8, endpoint=False)):
        centre = np.array([4.5 * np.cos(angle), rng.uniform(1.5, 2.5), 4.5 * np.sin(angle)])
        R = look_at_y_up(centre, np.array([rng.normal(0, 0.2), 1.0, rng.normal(0, 0.2)]))
        K = [[rng.uniform(1000, 1150), 0, rng.uniform(930, 990)], [0, rng.uniform(1000, 1150), rng.uniform(520, 560)],
             [0, 0, 1]]
        k1 = rng.uniform(-0.3, -0.1)
        cameras.append(Camera(K=K, R=R, t=-R @ centre, width=1920, height=1080, dist=[k1, 0, 0, 0, 0],
                              dist_model="plumb_bob", name=f"cam{i + 1}"))
    return CameraRig(tuple(cameras))


def cal_text(rig: CameraRig, bounds: str = "0 1079 0 1919") -> str:
    """The rig in calibration.cal layout, printed with the dataset's ~7 significant digits."""
    lines = [f"{len(rig)} 1"]
    for c in rig:
        lines += [bounds, f"{c.K[0, 0]:.6f} {c.K[1, 1]:.6f} {c.K[0, 2]:.6f} {c.K[1, 2]:.6f}", f"{c.dist[0]:.6f}"]
        lines += [" ".join(f"{v:.7f}" for v in row) for row in c.R]
        lines.append(" ".join(f"{v:.7f}" for v in c.t))
    return "\n".join(lines) + "\n"


@pytest.fixture()
def rig_and_file(tmp_path):
    rig = studio_rig()
    path = tmp_path / "calibration.cal"
    path.write_text(cal_text(rig))
    return rig, path


def test_round_trip_within_rounding(rig_and_file):
    rig, path = rig_and_file
    back = load_rig(path)  # dispatched by the .cal extension
    assert back.names == [f"cam{i}" for i in range(1, 9)]
    points = np.random.default_rng(0).uniform([-1, 0, -1], [1, 2, 1], size=(50, 3))
    for a, b in zip(rig, back):
        assert (b.width, b.height) == (1920, 1080)
        np.testing.assert_allclose(b.K, a.K, atol=5e-7)
        np.testing.assert_allclose(b.R, a.R, atol=1e-7)
        np.testing.assert_allclose(b.t, a.t, atol=5e-8)
        assert b.dist_model == "plumb_bob" and b.dist[0] == pytest.approx(a.dist[0], abs=5e-7)
        assert not np.any(b.dist[1:])
        np.testing.assert_allclose(b.project(points), a.project(points), atol=1e-3)


def test_bounds_order(rig_and_file, tmp_path):
    rig, _ = rig_and_file
    swapped = tmp_path / "swapped.cal"
    swapped.write_text(cal_text(rig, bounds="0 1919 0 1079"))
    # 'auto' takes the reading that puts the principal point (~960, ~540) near the image centre.
    assert {(c.width, c.height) for c in load_totalcapture(swapped)} == {(1920, 1080)}
    assert {(c.width, c.height) for c in load_totalcapture(swapped, bounds_order="rows_first")} == {(1080, 1920)}
    assert {(c.width, c.height) for c in load_totalcapture(swapped, bounds_order="cols_first")} == {(1920, 1080)}
    window = tmp_path / "window.cal"
    window.write_text(cal_text(rig, bounds="20 1059 40 1879"))
    cropped = load_totalcapture(window)
    assert (cropped[0].width, cropped[0].height) == (1840, 1040)
    np.testing.assert_allclose(cropped[0].K[:2, 2], rig[0].K[:2, 2] - [40, 20], atol=1e-5)


def test_z_up_world(rig_and_file):
    rig, path = rig_and_file
    y_up, z_up = load_totalcapture(path), load_rig(path, z_up=True)
    points_y_up = np.random.default_rng(1).uniform([-1, 0, -1], [1, 2, 1], size=(30, 3))
    points_z_up = points_y_up @ TOTALCAPTURE_Z_UP_FROM_Y_UP.T
    np.testing.assert_allclose(z_up.project(points_z_up), y_up.project(points_y_up), atol=1e-9)
    for a, b in zip(y_up, z_up):
        assert b.center[2] == pytest.approx(a.center[1])  # height is now z
        assert 1.5 < b.center[2] < 2.5
        # Upright camera in a Z-up world: its image "down" (camera +y) points along world -z.
        assert (b.R[1] @ [0, 0, 1]) < -0.8


@pytest.mark.parametrize("edit, words", [
    (lambda lines: lines[:-1], ["truncated", "8 cameras", "56"]),
    (lambda lines: lines + ["1 2 3"], ["longer than its header"]),
    (lambda lines: ["8"] + lines[1:], ["line 1", "camera count", "2 numbers"]),
    (lambda lines: ["8 1.5"] + lines[1:], ["line 1", "N_CAMERAS N_DISTORTION"]),
    (lambda lines: ["8 4"] + lines[1:], ["N_DISTORTION <= 3"]),
    (lambda lines: lines[:5] + ["0.1 0.2 x"] + lines[6:], ["line 6", "rotation row 2", "non-number"]),
    (lambda lines: lines[:2] + ["1000 1000 960"] + lines[3:], ["line 3", "fx fy cx cy", "4 numbers"]),
    (lambda lines: lines[:1] + ["0 1079 1919 0"] + lines[2:], ["camera 1", "max below its min"]),
    (lambda lines: lines[:4] + ["2 0 0", "0 1 0", "0 0 1"] + lines[7:], ["camera 1", "not a rotation"]),
    (lambda lines: [], ["empty"]),
])
def test_malformed_files_name_the_line(rig_and_file, edit, words):
    _, path = rig_and_file
    path.write_text("\n".join(edit(path.read_text().splitlines())))
    with pytest.raises(MvposeError) as info:
        load_totalcapture(path)
    assert str(path) in str(info.value)
    for word in words:
        assert word in str(info.value)
