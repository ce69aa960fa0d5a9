import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from mvpose_ros.core.pose3d.limb_priors import DEFAULT_PRIORS_RESOURCE, TEST_SUBJECTS, LimbPriors
from mvpose_ros.core.skeleton import H36M17, MPII16, Skeleton
from mvpose_ros.errors import MvposeError

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
PACKAGE_COPY = REPO / "mvpose_ros" / DEFAULT_PRIORS_RESOURCE
CONFIG_COPY = REPO / "config" / "limb_priors_h36m.yaml"


def _shared(*parts: str) -> Path:
    path = SHARED.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"needs ../shared ({path} is missing)")
    return path


@pytest.fixture(scope="module")
def bone_file() -> Path:
    return _shared("data", "cameras", "h36m_bone_lengths.json")


def _file_lengths_m(path: Path, subject: str) -> np.ndarray:
    table = json.loads(path.read_text())["per_subject"][subject]
    return np.array([table[e] for e in H36M17.edge_names]) / 1000.0


def test_from_bone_length_file_uses_training_subjects_only(bone_file):
    priors = LimbPriors.from_bone_length_file(bone_file)
    subjects = json.loads(bone_file.read_text())["per_subject"]
    training = [s for s in ("S1", "S5", "S6", "S7", "S8") if s in subjects]
    stacked = np.stack([_file_lengths_m(bone_file, s) for s in training])
    assert priors.skeleton is H36M17
    np.testing.assert_allclose(priors.lengths, stacked.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(priors.std, stacked.std(axis=0, ddof=1), rtol=1e-12)
    with_test = np.stack([_file_lengths_m(bone_file, s) for s in (*training, *TEST_SUBJECTS)]).mean(axis=0)
    assert np.abs(priors.lengths - with_test).max() > 1e-3  # the test subjects would have shifted the mean
    if "S6" not in subjects:
        assert "absent: S6" in priors.source
        with pytest.raises(MvposeError, match="no subject \\['S6'\\]"):
            LimbPriors.from_bone_length_file(bone_file, strict=True)
    # every subject of the file is an override; the default lengths are not the test subjects'
    assert set(priors.subjects) == set(subjects)
    np.testing.assert_allclose(priors.for_subject("S9").lengths, _file_lengths_m(bone_file, "S9"))
    assert not np.allclose(priors.lengths, _file_lengths_m(bone_file, "S9"), atol=1e-3)
    one = LimbPriors.from_bone_length_file(bone_file, subjects=("S11",), include_overrides=False)
    np.testing.assert_allclose(one.lengths, _file_lengths_m(bone_file, "S11"))
    assert (one.std == 0).all() and one.subjects == {}
    with pytest.raises(MvposeError, match="none of the subjects"):
        LimbPriors.from_bone_length_file(bone_file, subjects=("S42",))


def test_shipped_priors_are_in_sync_and_regenerable(bone_file, tmp_path):
    assert CONFIG_COPY.read_bytes() == PACKAGE_COPY.read_bytes(), "config/ copy differs from the package copy"
    shipped = LimbPriors.default()
    fresh = LimbPriors.from_bone_length_file(bone_file)
    np.testing.assert_allclose(shipped.lengths, fresh.lengths, atol=1e-6)
    np.testing.assert_allclose(shipped.std, fresh.std, atol=1e-6)
    assert shipped.subjects.keys() == fresh.subjects.keys()
    for name in fresh.subjects:
        np.testing.assert_allclose(shipped.subjects[name], fresh.subjects[name], atol=1e-6)
    fresh.save(tmp_path / "regenerated.yaml")
    assert (tmp_path / "regenerated.yaml").read_bytes() == PACKAGE_COPY.read_bytes()


def test_default_loads_without_shared_data():
    priors = LimbPriors.default()
    assert priors.skeleton is H36M17
    assert 0.40 < priors.length("r_hip-r_knee") < 0.50  # thigh of an adult, metres
    assert priors.for_subject("nobody") is priors
    assert CONFIG_COPY.read_bytes() == PACKAGE_COPY.read_bytes()


@pytest.mark.parametrize("clip", ["h36m_S1_posing_1.npz", "h36m_S11_walking_1.npz"])
def test_from_poses_of_real_clips_matches_s1_lengths(bone_file, clip):
    poses_m = np.load(_shared("data", "mocap", clip))["joints_3d_mm"].astype(np.float64) / 1000.0
    priors = LimbPriors.from_poses(poses_m)
    np.testing.assert_allclose(priors.lengths, _file_lengths_m(bone_file, "S1"), atol=1e-3)  # clips use S1's
    assert priors.std.max() < 1e-3  # a rigid mocap skeleton
    # NaN-aware: missing joints in a third of the frames change nothing
    holed = poses_m.copy()
    holed[::3, H36M17.index("l_wrist")] = np.nan
    holed[1::3, H36M17.index("head")] = np.nan
    np.testing.assert_allclose(LimbPriors.from_poses(holed).lengths, priors.lengths, atol=1e-4)
    with pytest.raises(MvposeError, match="metres"):
        LimbPriors.from_poses(poses_m * 1000.0)


def test_from_poses_needs_every_bone():
    rng = np.random.default_rng(0)
    poses = rng.normal(scale=0.3, size=(10, 17, 3))
    poses[:, H36M17.index("head")] = np.nan
    with pytest.raises(MvposeError, match="bone 'neck_nose-head'"):
        LimbPriors.from_poses(poses)


def test_save_load_round_trip(tmp_path):
    priors = LimbPriors.default().with_min_std(0.005)
    assert priors.std.min() >= 0.005
    path = tmp_path / "priors.yaml"
    priors.save(path)
    again = LimbPriors.load(path)
    assert again.skeleton is H36M17 and again.source == priors.source
    np.testing.assert_allclose(again.lengths, priors.lengths, atol=5e-7)
    np.testing.assert_allclose(again.std, priors.std, atol=5e-7)
    np.testing.assert_allclose(again.for_subject("S5").lengths, priors.for_subject("S5").lengths, atol=5e-7)
    doc = yaml.safe_load(path.read_text())
    assert list(doc["lengths"]) == H36M17.edge_names and doc["units"] == "m"


def test_custom_skeleton_round_trip_writes_its_tree(tmp_path):
    custom = Skeleton("arm3", ("shoulder", "elbow", "wrist"), (-1, 0, 1))
    priors = LimbPriors(custom, [0.3, 0.25], [0.01, 0.01], {"me": [0.31, 0.24]}, "hand made")
    priors.save(tmp_path / "arm.yaml")
    again = LimbPriors.load(tmp_path / "arm.yaml")
    assert again.skeleton == custom and again.edge_names == ["shoulder-elbow", "elbow-wrist"]
    np.testing.assert_allclose(again.for_subject("me").lengths, [0.31, 0.24])
    mpii = LimbPriors(MPII16, np.full(15, 0.2), np.zeros(15))
    mpii.save(tmp_path / "mpii.yaml")
    assert "joint_names" not in yaml.safe_load((tmp_path / "mpii.yaml").read_text())
    assert LimbPriors.load(tmp_path / "mpii.yaml").skeleton is MPII16


def _write_variant(tmp_path: Path, edit) -> Path:
    doc = yaml.safe_load(PACKAGE_COPY.read_text())
    edit(doc)
    path = tmp_path / "variant.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _rename_edge(doc):
    doc["lengths"]["pelvis-nose"] = doc["lengths"].pop("pelvis-spine")


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (_rename_edge, "field 'lengths': unknown edge 'pelvis-nose'"),
        (lambda d: d["std"].pop("r_elbow-r_wrist"), "field 'std': missing edge 'r_elbow-r_wrist'"),
        (lambda d: d["lengths"].update({"pelvis-r_hip": -0.1}), "edge 'pelvis-r_hip' must be finite and > 0"),
        (lambda d: d["lengths"].update({"pelvis-r_hip": "long"}), "edge 'pelvis-r_hip' must be a number"),
        (lambda d: d["subjects"]["S1"].pop("pelvis-spine"), "subject 'S1': missing edge 'pelvis-spine'"),
        (lambda d: d.update({"skeleton": "smpl24"}), "field 'skeleton': unknown skeleton 'smpl24'"),
        (lambda d: d.update({"units": "inch"}), "field 'units'"),
        (lambda d: d.pop("std"), "missing field 'std'"),
    ],
)
def test_load_errors_name_file_and_edge(tmp_path, edit, message):
    path = _write_variant(tmp_path, edit)
    with pytest.raises(MvposeError, match=message) as info:
        LimbPriors.load(path)
    assert str(path) in str(info.value)


def test_load_accepts_millimetres_and_rejects_non_yaml(tmp_path):
    def to_mm(doc):
        doc["units"] = "mm"
        for key in ("lengths", "std"):
            doc[key] = {e: v * 1000.0 for e, v in doc[key].items()}
        doc.pop("subjects")

    priors = LimbPriors.load(_write_variant(tmp_path, to_mm))
    np.testing.assert_allclose(priors.lengths, LimbPriors.default().lengths, rtol=1e-12)
    bad = tmp_path / "bad.yaml"
    bad.write_text("lengths: [unclosed\n")
    with pytest.raises(MvposeError, match="bad.yaml: cannot read YAML"):
        LimbPriors.load(bad)
    bad.write_text("- a list\n")
    with pytest.raises(MvposeError, match="top level must be a mapping"):
        LimbPriors.load(bad)
    with pytest.raises(MvposeError, match="missing.yaml"):
        LimbPriors.load(tmp_path / "missing.yaml")


def test_bone_length_file_errors(tmp_path, bone_file):
    data = json.loads(bone_file.read_text())
    del data["per_subject"]["S5"]["pelvis-spine"]
    path = tmp_path / "lengths.json"
    path.write_text(json.dumps(data))
    with pytest.raises(MvposeError, match="lengths.json: subject 'S5': missing edge 'pelvis-spine'"):
        LimbPriors.from_bone_length_file(path)
    path.write_text("{not json")
    with pytest.raises(MvposeError, match="lengths.json: cannot read JSON"):
        LimbPriors.from_bone_length_file(path)


def test_constructor_validates_shapes():
    with pytest.raises(MvposeError, match=r"lengths must have shape \(16,\)"):
        LimbPriors(H36M17, np.ones(15), np.ones(16))
    with pytest.raises(MvposeError, match="std must be finite and >= 0"):
        LimbPriors(H36M17, np.ones(16), -np.ones(16))
    with pytest.raises(MvposeError, match="subject 'x'"):
        LimbPriors(H36M17, np.ones(16), np.ones(16), {"x": np.zeros(16)})
    priors = LimbPriors(H36M17, np.ones(16), np.ones(16))
    with pytest.raises(ValueError):
        priors.lengths[0] = 2.0  # read-only
    with pytest.raises(MvposeError, match="min std"):
        priors.with_min_std(-1.0)
