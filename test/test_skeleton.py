import json
from pathlib import Path

import numpy as np
import pytest

from mvpose_ros.core.skeleton import (
    BLAZEPOSE33,
    COCO17,
    H36M17,
    H36M_MPII_UNION20,
    MPII16,
    SKELETONS,
    TOTALCAPTURE21,
    Skeleton,
    get_skeleton,
)
from mvpose_ros.errors import MvposeError

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
H36M_CLIPS = ("h36m_S1_posing_1.npz", "h36m_S11_walking_1.npz", "h36m_S11_sitting_1.npz")


def _shared(*parts: str) -> Path:
    path = SHARED.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"needs ../shared ({path} is missing)")
    return path


def test_h36m17_order_and_tree():
    assert H36M17.num_joints == 17
    assert H36M17.root == H36M17.index("pelvis") == 0
    assert H36M17.parents == (-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15)
    assert H36M17.edges[0] == (0, 1) and len(H36M17.edges) == 16
    assert H36M17.edge_names[9] == "neck_nose-head"
    assert sorted(H36M17.children(H36M17.index("thorax"))) == [9, 11, 14]
    order = H36M17.topological_order
    assert all(order.index(p) < order.index(c) for p, c in H36M17.edges)


@pytest.mark.parametrize("skeleton", list(SKELETONS.values()), ids=list(SKELETONS))
def test_every_skeleton_is_a_tree_rooted_once(skeleton):
    order = skeleton.topological_order
    assert sorted(order) == list(range(skeleton.num_joints))
    assert all(order.index(p) < order.index(c) for p, c in skeleton.edges)
    assert len(skeleton.edges) == skeleton.num_joints - 1
    assert get_skeleton(skeleton.name) is skeleton


def test_joint_counts_and_dataset_index_order():
    assert (MPII16.num_joints, COCO17.num_joints, BLAZEPOSE33.num_joints) == (16, 17, 33)
    assert (TOTALCAPTURE21.num_joints, H36M_MPII_UNION20.num_joints) == (21, 20)
    # spot checks of each dataset's own indexing
    assert MPII16.index("r_ankle") == 0 and MPII16.index("pelvis") == 6 and MPII16.index("head_top") == 9
    assert MPII16.index("l_wrist") == 15
    assert COCO17.index("nose") == 0 and COCO17.index("l_shoulder") == 5 and COCO17.index("r_ankle") == 16
    assert BLAZEPOSE33.index("l_shoulder") == 11 and BLAZEPOSE33.index("l_hip") == 23
    assert BLAZEPOSE33.index("r_foot_index") == 32 and BLAZEPOSE33.index("l_ear") == 7


def test_total_capture_parents_follow_the_dataset_skeleton():
    expected = {
        "Spine": "Hips", "Spine1": "Spine", "Spine2": "Spine1", "Spine3": "Spine2", "Neck": "Spine3",
        "Head": "Neck", "RightShoulder": "Spine3", "RightArm": "RightShoulder", "RightForeArm": "RightArm",
        "RightHand": "RightForeArm", "LeftShoulder": "Spine3", "LeftArm": "LeftShoulder",
        "LeftForeArm": "LeftArm", "LeftHand": "LeftForeArm", "RightUpLeg": "Hips", "RightLeg": "RightUpLeg",
        "RightFoot": "RightLeg", "LeftUpLeg": "Hips", "LeftLeg": "LeftUpLeg", "LeftFoot": "LeftLeg",
    }
    names = TOTALCAPTURE21.joint_names
    got = {names[c]: names[p] for p, c in TOTALCAPTURE21.edges}
    assert got == expected
    assert names[TOTALCAPTURE21.root] == "Hips"


def test_union20_keeps_h36m_tree_and_official_slots():
    union = H36M_MPII_UNION20
    for p, c in H36M17.edges:
        child, parent = H36M17.joint_names[c], H36M17.joint_names[p]
        assert union.joint_names[union.parents[union.index(child)]] == parent
    # official order: 8 thorax (MPII), 9 neck (H36M), 10 upper neck, 11 nose, 12 head, 13 head top
    assert union.joint_names[8:14] == ("mpii_thorax", "thorax", "mpii_upper_neck", "neck_nose", "head", "mpii_head_top")


def test_lookup_errors_name_the_thing():
    with pytest.raises(MvposeError, match="no joint 'nose'"):
        H36M17.index("nose")
    with pytest.raises(MvposeError, match="no edge 'head-pelvis'"):
        H36M17.edge_index("head-pelvis")
    assert H36M17.edge_index("pelvis-spine") == 6
    with pytest.raises(MvposeError, match="unknown skeleton 'smpl24'"):
        get_skeleton("smpl24")


@pytest.mark.parametrize(
    ("names", "parents", "message"),
    [
        (("a", "a"), (-1, 0), "duplicate"),
        (("a", "b"), (-1, -1), "exactly one root"),
        (("a", "b", "c"), (-1, 2, 1), "tree"),
        (("a", "b"), (-1,), "parents"),
        (("a", "b"), (-1, 5), "out of range"),
    ],
)
def test_malformed_skeletons_are_refused(names, parents, message):
    with pytest.raises(MvposeError, match=message):
        Skeleton("bad", names, parents)


def test_bone_lengths_propagate_nan_and_check_joint_count():
    rng = np.random.default_rng(0)
    poses = rng.normal(size=(4, 17, 3))
    poses[1, 10] = np.nan  # head missing: only neck_nose-head is unknown
    lengths = H36M17.bone_lengths(poses)
    assert lengths.shape == (4, 16)
    assert np.isnan(lengths[1, H36M17.edge_index("neck_nose-head")])
    assert np.isfinite(np.delete(lengths[1], H36M17.edge_index("neck_nose-head"))).all()
    with pytest.raises(MvposeError, match="16 joints"):
        H36M17.bone_lengths(poses[:, :16])


@pytest.mark.parametrize("clip", H36M_CLIPS)
def test_h36m_clips_have_subject_s1_bone_lengths(clip):
    table = json.loads(_shared("data", "cameras", "h36m_bone_lengths.json").read_text())
    assert table["joint_order"] == list(H36M17.joint_names) and table["parents"] == list(H36M17.parents)
    s1 = np.array([table["per_subject"]["S1"][name] for name in H36M17.edge_names])
    poses = np.load(_shared("data", "mocap", clip))["joints_3d_mm"]
    lengths = H36M17.bone_lengths(poses)  # (F, E) mm
    assert np.abs(lengths - s1).max() < 1.0  # rigid S1 skeleton in every frame, within 1 mm
