from pathlib import Path

import numpy as np
import pytest

from mvpose_ros.core.geometry.camera import quaternion_to_rotation
from mvpose_ros.core.joint_maps import (
    BLAZEPOSE33_TO_H36M17,
    COCO17_TO_H36M17,
    H36M17_TO_UNION20,
    JOINT_MAPS,
    MPII16_TO_H36M17,
    MPII16_TO_UNION20,
    TOTALCAPTURE21_TO_H36M17,
    UNION20_TO_H36M17,
    JointMap,
    get_joint_map,
    to_h36m17,
)
from mvpose_ros.core.skeleton import BLAZEPOSE33, COCO17, H36M17, MPII16, TOTALCAPTURE21
from mvpose_ros.errors import MvposeError

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
LIMBS = [f"{s}_{j}" for s in ("l", "r") for j in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist")]


@pytest.fixture(scope="module")
def h36m_poses() -> np.ndarray:
    """(F, 17, 3) metres: real H36M motion, every 10th frame of two clips."""
    clips = [SHARED / "data" / "mocap" / name for name in ("h36m_S1_posing_1.npz", "h36m_S11_walking_1.npz")]
    if not all(c.exists() for c in clips):
        pytest.skip(f"needs ../shared mocap clips ({clips[0].parent} is missing)")
    return np.concatenate([np.load(c)["joints_3d_mm"][::10] for c in clips]).astype(np.float64) / 1000.0


def _idx(name: str) -> int:
    return H36M17.index(name)


def _face_points(h36m: np.ndarray) -> dict[str, np.ndarray]:
    """Eyes and ears around H36M's head joint, symmetric so that their mean is the head joint."""
    lateral = h36m[:, _idx("l_shoulder")] - h36m[:, _idx("r_shoulder")]
    lateral /= np.linalg.norm(lateral, axis=-1, keepdims=True)
    up = h36m[:, _idx("head")] - h36m[:, _idx("neck_nose")]
    forward = np.cross(lateral, up)
    forward /= np.linalg.norm(forward, axis=-1, keepdims=True)
    head = h36m[:, _idx("head")]
    return {
        "l_eye": head + 0.03 * lateral + 0.06 * forward, "r_eye": head - 0.03 * lateral + 0.06 * forward,
        "l_ear": head + 0.075 * lateral - 0.06 * forward, "r_ear": head - 0.075 * lateral - 0.06 * forward,
    }


def _detector_array(h36m: np.ndarray, skeleton) -> np.ndarray:
    """A COCO/BlazePose-style array built from H36M poses; joints with no H36M counterpart stay NaN."""
    out = np.full((h36m.shape[0], skeleton.num_joints, 3), np.nan)
    for name in LIMBS:
        out[:, skeleton.index(name)] = h36m[:, _idx(name)]
    out[:, skeleton.index("nose")] = h36m[:, _idx("neck_nose")]
    for name, points in _face_points(h36m).items():
        out[:, skeleton.index(name)] = points
    return out


def _check_detector_round_trip(mapped: np.ndarray, h36m: np.ndarray) -> None:
    exact = [*LIMBS, "pelvis", "neck_nose", "head"]
    cols = [_idx(n) for n in exact]
    np.testing.assert_allclose(mapped[:, cols], h36m[:, cols], atol=1e-4)  # H36M pelvis = hip midpoint
    # thorax/spine are approximations: measured 5 cm / 4.5 cm mean offset on H36M; bound them
    for name, bound in (("thorax", 0.07), ("spine", 0.08)):
        error = np.linalg.norm(mapped[:, _idx(name)] - h36m[:, _idx(name)], axis=-1)
        assert error.mean() < bound and error.max() < 2 * bound


def test_coco_built_from_real_h36m_maps_back(h36m_poses):
    coco = _detector_array(h36m_poses, COCO17)
    assert np.isfinite(coco).all()
    _check_detector_round_trip(COCO17_TO_H36M17(coco), h36m_poses)


def test_blazepose_ignores_its_unused_points(h36m_poses):
    blaze = _detector_array(h36m_poses, BLAZEPOSE33)
    assert np.isnan(blaze[:, BLAZEPOSE33.index("l_heel")]).all()  # unused joints are NaN ...
    mapped = BLAZEPOSE33_TO_H36M17(blaze)
    assert np.isfinite(mapped).all()  # ... and must not leak into any target
    _check_detector_round_trip(mapped, h36m_poses)


def test_mpii_and_total_capture_built_from_real_h36m(h36m_poses):
    mpii = np.full((h36m_poses.shape[0], 16, 3), np.nan)
    for name in [*LIMBS, "pelvis", "thorax"]:
        mpii[:, MPII16.index(name)] = h36m_poses[:, _idx(name)]
    mpii[:, MPII16.index("head_top")] = h36m_poses[:, _idx("head")]
    mpii[:, MPII16.index("upper_neck")] = 2 * h36m_poses[:, _idx("neck_nose")] - h36m_poses[:, _idx("head")]
    mapped = MPII16_TO_H36M17(mpii)
    keep = [j for j in range(17) if j != _idx("spine")]
    np.testing.assert_allclose(mapped[:, keep], h36m_poses[:, keep], atol=1e-12)
    assert np.linalg.norm(mapped[:, _idx("spine")] - h36m_poses[:, _idx("spine")], axis=-1).mean() < 0.08

    names = {"pelvis": "Hips", "spine": "Spine", "thorax": "Neck", "neck_nose": "Head", "r_hip": "RightUpLeg",
             "r_knee": "RightLeg", "r_ankle": "RightFoot", "l_hip": "LeftUpLeg", "l_knee": "LeftLeg",
             "l_ankle": "LeftFoot", "r_shoulder": "RightArm", "r_elbow": "RightForeArm", "r_wrist": "RightHand",
             "l_shoulder": "LeftArm", "l_elbow": "LeftForeArm", "l_wrist": "LeftHand"}
    tc = np.full((h36m_poses.shape[0], 21, 3), np.nan)
    for h, t in names.items():
        tc[:, TOTALCAPTURE21.index(t)] = h36m_poses[:, _idx(h)]
    mapped, conf = TOTALCAPTURE21_TO_H36M17(tc, np.ones(tc.shape[:-1]))
    assert np.isnan(mapped[:, _idx("head")]).all() and (conf[:, _idx("head")] == 0).all()
    keep = [j for j in range(17) if j != _idx("head")]
    np.testing.assert_array_equal(mapped[:, keep], h36m_poses[:, keep])
    assert (conf[:, keep] == 1).all()


def test_maps_commute_with_similarity_transforms_2d_and_3d(h36m_poses):
    rng = np.random.default_rng(1)
    coco = _detector_array(h36m_poses, COCO17)
    quaternion = rng.normal(size=4)
    rotation = quaternion_to_rotation(quaternion / np.linalg.norm(quaternion))
    moved = 1.7 * coco @ rotation.T + np.array([0.4, -2.0, 1.0])
    np.testing.assert_allclose(
        COCO17_TO_H36M17(moved), 1.7 * COCO17_TO_H36M17(coco) @ rotation.T + np.array([0.4, -2.0, 1.0]), atol=1e-12
    )
    pixels = coco[..., :2] * 500.0 + 300.0  # 2D input: same weights per coordinate
    np.testing.assert_allclose(COCO17_TO_H36M17(pixels), COCO17_TO_H36M17(coco)[..., :2] * 500.0 + 300.0)


def test_leading_batch_shape_and_confidence_minimum():
    rng = np.random.default_rng(2)
    points = rng.uniform(0, 1000, size=(5, 4, 17, 2))  # (F, V, J, 2) pixels
    conf = rng.uniform(0.2, 1.0, size=(5, 4, 17))
    mapped, mapped_conf = COCO17_TO_H36M17(points, conf)
    assert mapped.shape == (5, 4, 17, 2) and mapped_conf.shape == (5, 4, 17)
    hips = [COCO17.index("l_hip"), COCO17.index("r_hip")]
    np.testing.assert_allclose(mapped[..., _idx("pelvis"), :], points[..., hips, :].mean(axis=-2))
    np.testing.assert_array_equal(mapped_conf[..., _idx("pelvis")], conf[..., hips].min(axis=-1))
    face = [COCO17.index(n) for n in ("l_eye", "r_eye", "l_ear", "r_ear")]
    np.testing.assert_array_equal(mapped_conf[..., _idx("head")], conf[..., face].min(axis=-1))
    np.testing.assert_array_equal(mapped_conf[..., _idx("r_knee")], conf[..., COCO17.index("r_knee")])


def test_nan_source_spoils_only_its_users():
    rng = np.random.default_rng(3)
    points = rng.normal(size=(3, 17, 2))
    conf = np.full((3, 17), 0.9)
    points[0, COCO17.index("l_hip")] = np.nan
    points[1, COCO17.index("r_ear"), 0] = np.nan  # one coordinate is enough
    points[2, COCO17.index("nose")] = np.inf
    conf[2, COCO17.index("l_wrist")] = np.nan
    mapped, mapped_conf = COCO17_TO_H36M17(points, conf)
    bad = np.isnan(mapped).any(axis=-1)
    assert {H36M17.joint_names[j] for j in np.flatnonzero(bad[0])} == {"pelvis", "l_hip", "spine"}
    assert {H36M17.joint_names[j] for j in np.flatnonzero(bad[1])} == {"head"}
    assert {H36M17.joint_names[j] for j in np.flatnonzero(bad[2])} == {"neck_nose"}
    assert (mapped_conf[bad] == 0).all() and (mapped_conf[~bad & (mapped_conf > 0)] == 0.9).all()
    assert mapped_conf[2, _idx("l_wrist")] == 0  # NaN confidence counts as 0


def test_union_maps():
    rng = np.random.default_rng(4)
    h36m = rng.normal(size=(2, 17, 3))
    np.testing.assert_array_equal(UNION20_TO_H36M17(H36M17_TO_UNION20(h36m)), h36m)
    union = H36M17_TO_UNION20(h36m)
    assert np.isnan(union[:, [8, 10, 13]]).all()  # MPII-only slots stay empty
    mpii = rng.normal(size=(2, 16, 2))
    union = MPII16_TO_UNION20(mpii)
    np.testing.assert_array_equal(union[:, 8], mpii[:, MPII16.index("thorax")])
    np.testing.assert_array_equal(union[:, 13], mpii[:, MPII16.index("head_top")])
    assert np.isnan(union[:, [7, 9, 11, 12]]).all()  # belly, H36M neck, nose, head: not in MPII


def test_registry_lookup_and_identity():
    assert get_joint_map("coco17") is COCO17_TO_H36M17
    assert get_joint_map(BLAZEPOSE33, "h36m17") is BLAZEPOSE33_TO_H36M17
    assert len(JOINT_MAPS) == 7
    rng = np.random.default_rng(5)
    h36m = rng.normal(size=(3, 17, 3))
    np.testing.assert_array_equal(get_joint_map(H36M17)(h36m), h36m)
    np.testing.assert_array_equal(to_h36m17(h36m, "h36m17"), h36m)
    with pytest.raises(MvposeError, match="no joint map from 'h36m17' to 'coco17'"):
        get_joint_map("h36m17", "coco17")
    for joint_map in JOINT_MAPS.values():
        rows = joint_map.weights.sum(axis=1)
        assert np.all((np.abs(rows - 1) < 1e-12) | (rows == 0))


def test_bad_maps_and_inputs_are_refused():
    with pytest.raises(MvposeError, match="sum to 1"):
        JointMap.from_names(COCO17, H36M17, {"pelvis": {"l_hip": 0.5, "r_hip": 0.4}})
    with pytest.raises(MvposeError, match="unknown target joints"):
        JointMap.from_names(COCO17, H36M17, {"chin": "nose"})
    with pytest.raises(MvposeError, match="no joint 'chin'"):
        JointMap.from_names(COCO17, H36M17, {"head": "chin"})
    with pytest.raises(MvposeError, match="entries"):
        JointMap(COCO17, H36M17, (((0, 1.0),),))
    with pytest.raises(MvposeError, match=r"\(\.\.\., 17, D\)"):
        COCO17_TO_H36M17(np.zeros((2, 16, 2)))
    with pytest.raises(MvposeError, match="confidences"):
        COCO17_TO_H36M17(np.zeros((2, 17, 2)), np.ones((2, 16)))
