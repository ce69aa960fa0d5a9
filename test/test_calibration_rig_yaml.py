"""Native rig YAML: exact round trip, strict validation, shipped rigs."""

import numpy as np
import pytest
import yaml

from mvpose_ros.core.calibration import SHIPPED_RIG_DIR, load_rig, load_shipped_rig, shipped_rig_path
from mvpose_ros.core.calibration.h36m import load_h36m
from mvpose_ros.core.calibration.rig_yaml import load_rig_yaml, rig_to_dict, save_rig_yaml
from mvpose_ros.core.geometry.camera import Camera, CameraRig, quaternion_to_rotation
from mvpose_ros.errors import MvposeError

SHIPPED_H36M = ("S1", "S5", "S6", "S7", "S8", "S9", "S11")


def random_rig(seed: int) -> CameraRig:
    rng = np.random.default_rng(seed)
    cameras = []
    for i, model in enumerate(("none", "plumb_bob", "h36m", "plumb_bob")):
        q = rng.normal(size=4)
        K = [[rng.uniform(500, 2000), rng.uniform(-1, 1), rng.uniform(300, 700)],
             [0.0, rng.uniform(500, 2000), rng.uniform(300, 700)], [0, 0, 1]]
        dist = rng.normal(scale=[0.1, 0.05, 1e-3, 1e-3, 1e-2])[: 0 if model == "none" else 5]
        width, height = (int(v) for v in rng.integers(64, 4000, size=2))
        cameras.append(Camera(K=K, R=quaternion_to_rotation(q), t=rng.normal(size=3) * 3, width=width, height=height,
                              dist=dist, dist_model=model, name=f"c{i}"))
    return CameraRig(tuple(cameras), world_frame="lab")


def test_round_trip_is_bit_exact(tmp_path):
    rig = random_rig(0)
    path = save_rig_yaml(rig, tmp_path / "sub" / "rig.yaml", header="made by a test\nsecond line")
    text = path.read_text()
    assert text.startswith("# made by a test\n# second line\n")
    back = load_rig_yaml(path)
    assert back.world_frame == "lab" and back.names == rig.names
    for a, b in zip(rig, back):
        for field in ("K", "R", "t", "dist"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), field
        assert (a.width, a.height, a.dist_model, a.frame_id) == (b.width, b.height, b.dist_model, b.frame_id)


def test_numeric_serial_names_survive(tmp_path):
    rig = load_shipped_rig("h36m_S9")
    path = save_rig_yaml(rig, tmp_path / "r.yaml")
    assert load_rig_yaml(path).names == ["54138969", "55011271", "58860488", "60457274"]
    data = yaml.safe_load(path.read_text())
    data["cameras"][0]["name"] = 54138969  # a hand-written, unquoted serial reads as an int
    path.write_text(yaml.safe_dump(data))
    assert load_rig_yaml(path).names[0] == "54138969"


def write_rig(tmp_path, mutate) -> str:
    data = rig_to_dict(random_rig(1))
    mutate(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


@pytest.mark.parametrize("mutate, words", [
    (lambda d: d["cameras"][1].pop("K"), ["camera 'c1'", "missing", "K"]),
    (lambda d: d["cameras"][1].update(K=[[1, 0, 0], [0, 1, 0]]), ["camera 'c1'", "'K'", "shape"]),
    (lambda d: d["cameras"][1].update(K=[[1, 0, 5], [0, 1, 5], [0, 0, 2]]), ["camera 'c1'", "'K'"]),
    (lambda d: d["cameras"][2].update(R_world_to_cam=[[1, 0, 0], [0, 1, 0], [0, 0, 2]]),
     ["camera 'c2'", "R_world_to_cam", "not a rotation"]),
    (lambda d: d["cameras"][2].update(R_world_to_cam=[[1, 0, 0], [0, 1, 0], [0, 0, -1]]), ["c2", "rotation"]),
    (lambda d: d["cameras"][0].update(t_world_to_cam=[1, 2, "x"]), ["camera 'c0'", "t_world_to_cam", "number"]),
    (lambda d: d["cameras"][0].update(t_world_to_cam=[1, 2, float("nan")]), ["c0", "finite"]),
    (lambda d: d["cameras"][0].update(width=0), ["camera 'c0'", "'width'"]),
    (lambda d: d["cameras"][0].update(height=12.5), ["camera 'c0'", "'height'", "integer"]),
    (lambda d: d["cameras"][0].update(width=True), ["'width'", "integer"]),
    (lambda d: d["cameras"][1].update(D=[0.1, 0.2]), ["camera 'c1'", "'D'", "5 numbers"]),
    (lambda d: d["cameras"][1].update(distortion_model="fisheye"), ["camera 'c1'", "distortion_model"]),
    (lambda d: d["cameras"][1].update(focal=3), ["camera 'c1'", "unknown field", "focal"]),
    (lambda d: d["cameras"][1].update(name=""), ["cameras[1]", "'name'"]),
    (lambda d: d["cameras"][1].update(frame_id=None), ["camera 'c1'", "frame_id"]),
    (lambda d: d["cameras"][1].update(name="c0"), ["duplicate", "c0"]),
    (lambda d: d["cameras"].append("oops"), ["cameras[4]", "mapping"]),
    (lambda d: d.update(cameras=[]), ["cameras", "non-empty"]),
    (lambda d: d.update(worldframe="x"), ["unknown top-level", "worldframe"]),
    (lambda d: d.update(world_frame=3), ["world_frame"]),
])
def test_validation_names_file_camera_and_field(tmp_path, mutate, words):
    path = write_rig(tmp_path, mutate)
    with pytest.raises(MvposeError) as info:
        load_rig_yaml(path)
    message = str(info.value)
    assert path in message
    for word in words:
        assert word in message


def test_unreadable_files(tmp_path):
    with pytest.raises(MvposeError, match="does not exist"):
        load_rig_yaml(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("cameras: [\n  - name: a\n")
    with pytest.raises(MvposeError, match="not valid YAML"):
        load_rig_yaml(bad)
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(MvposeError, match="must be a mapping"):
        load_rig_yaml(bad)
    python_object = tmp_path / "unsafe.yaml"
    python_object.write_text("cameras: !!python/object/apply:os.system ['true']\n")
    with pytest.raises(MvposeError, match="not valid YAML"):
        load_rig_yaml(python_object)


def test_shipped_rigs_exist_and_load_without_shared():
    for subject in SHIPPED_H36M:
        rig = load_shipped_rig(f"h36m_{subject}")
        assert rig.names == ["54138969", "55011271", "58860488", "60457274"]
        assert all(c.dist_model == "h36m" for c in rig)
        # Real H36M cameras stand ~1.5 m up, 3.5-5.5 m from the origin, looking at it.
        for camera in rig:
            assert 1.0 < camera.center[2] < 2.0
            assert 3.0 < np.linalg.norm(camera.center[:2]) < 6.0
            assert camera.in_image(camera.project(np.array([0.0, 0.0, 1.0])))
        assert shipped_rig_path(f"h36m_{subject}").stat().st_size < 4000
    assert len(load_shipped_rig("pose2sim_single")) == 4
    with pytest.raises(MvposeError, match="available: .*h36m_S9"):
        shipped_rig_path("h36m_S2")


def test_shipped_h36m_rigs_equal_the_shared_json(shared_dir):
    json_path = shared_dir / "data/cameras/h36m_cameras.json"
    for subject in SHIPPED_H36M:
        shipped = load_rig(SHIPPED_RIG_DIR / f"h36m_{subject}.yaml")
        fresh = load_h36m(json_path, subject=subject)
        for a, b in zip(shipped, fresh):
            for field in ("K", "R", "t", "dist"):
                assert np.array_equal(getattr(a, field), getattr(b, field)), (subject, a.name, field)
