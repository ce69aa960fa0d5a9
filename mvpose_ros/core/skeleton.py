"""Skeletons as data: joint names and a parent tree; the Human3.6M 17-joint default and other joint sets.

Every skeleton is a tree with one root so that bone lengths, limb priors and pictorial models are defined.
Joint sets whose own drawing graphs have cycles or no pelvis (COCO, BlazePose) get a tree chosen here, said
at each definition. Side prefixes are ``l_`` / ``r_`` everywhere except Total Capture, which keeps the
dataset's own names so that its files can be matched by name.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mvpose_ros.errors import MvposeError

__all__ = [
    "Skeleton",
    "H36M17",
    "MPII16",
    "COCO17",
    "BLAZEPOSE33",
    "TOTALCAPTURE21",
    "H36M_MPII_UNION20",
    "SKELETONS",
    "get_skeleton",
]


@dataclass(frozen=True)
class Skeleton:
    """A kinematic tree: ``parents[j]`` is the parent of joint j, -1 for the one root.

    Edges are (parent, child) pairs in the order of the children.
    """

    name: str
    joint_names: tuple[str, ...]
    parents: tuple[int, ...]

    def __post_init__(self) -> None:
        names, parents = tuple(self.joint_names), tuple(int(p) for p in self.parents)
        object.__setattr__(self, "joint_names", names)
        object.__setattr__(self, "parents", parents)
        if len(names) != len(parents):
            raise MvposeError(f"skeleton '{self.name}': {len(names)} joint names but {len(parents)} parents")
        if len(set(names)) != len(names):
            raise MvposeError(f"skeleton '{self.name}': duplicate joint names")
        roots = [j for j, p in enumerate(parents) if p == -1]
        if len(roots) != 1:
            raise MvposeError(f"skeleton '{self.name}': needs exactly one root (parent -1), has {len(roots)}")
        if any(p < -1 or p >= len(parents) for p in parents):
            raise MvposeError(f"skeleton '{self.name}': parent index out of range")
        _ = self.topological_order  # raises on cycles

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    @property
    def root(self) -> int:
        return self.parents.index(-1)

    @property
    def edges(self) -> list[tuple[int, int]]:
        """(parent, child) for every non-root joint, in child order."""
        return [(p, j) for j, p in enumerate(self.parents) if p >= 0]

    @property
    def edge_names(self) -> list[str]:
        """'parent-child' names, as in the bone-length files."""
        return [f"{self.joint_names[p]}-{self.joint_names[c]}" for p, c in self.edges]

    @cached_property
    def topological_order(self) -> tuple[int, ...]:
        """Joints ordered so that every parent comes before its children (root first)."""
        children: dict[int, list[int]] = {j: [] for j in range(self.num_joints)}
        for p, c in self.edges:
            children[p].append(c)
        order, frontier = [], [self.root]
        while frontier:
            j = frontier.pop(0)
            order.append(j)
            frontier.extend(children[j])
        if len(order) != self.num_joints:
            raise MvposeError(f"skeleton '{self.name}': parents do not form a tree")
        return tuple(order)

    def children(self, joint: int) -> list[int]:
        return [c for p, c in self.edges if p == joint]

    def edge_index(self, name: str) -> int:
        """Index of the edge called 'parent-child' in ``edges``; MvposeError if there is none."""
        try:
            return self.edge_names.index(name)
        except ValueError as exc:
            raise MvposeError(f"skeleton '{self.name}' has no edge '{name}'") from exc

    def index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError as exc:
            raise MvposeError(f"skeleton '{self.name}' has no joint '{name}'") from exc

    def bone_lengths(self, poses: np.ndarray) -> np.ndarray:
        """(..., J, D) poses -> (..., E) bone lengths in the edge order (NaN where an end is NaN)."""
        poses = np.asarray(poses, dtype=np.float64)
        if poses.shape[-2] != self.num_joints:
            raise MvposeError(
                f"skeleton '{self.name}': poses have {poses.shape[-2]} joints, expected {self.num_joints}"
            )
        p, c = np.array(self.edges).T
        return np.linalg.norm(poses[..., c, :] - poses[..., p, :], axis=-1)


#: Human3.6M 17 joints in the order used throughout the project.
H36M17 = Skeleton(
    name="h36m17",
    joint_names=(
        "pelvis", "r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle", "spine",
        "thorax", "neck_nose", "head", "l_shoulder", "l_elbow", "l_wrist",
        "r_shoulder", "r_elbow", "r_wrist",
    ),
    parents=(-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15),
)


def _parents(names: tuple[str, ...], parent_of: dict[str, str | None]) -> tuple[int, ...]:
    """Parent indices from a child -> parent-name table (None for the root)."""
    return tuple(-1 if parent_of[n] is None else names.index(parent_of[n]) for n in names)


#: MPII Human Pose, 16 joints in the dataset's index order (0 r_ankle ... 15 l_wrist); root = pelvis.
_MPII_NAMES = (
    "r_ankle", "r_knee", "r_hip", "l_hip", "l_knee", "l_ankle", "pelvis", "thorax",
    "upper_neck", "head_top", "r_wrist", "r_elbow", "r_shoulder", "l_shoulder", "l_elbow", "l_wrist",
)
MPII16 = Skeleton(
    name="mpii16",
    joint_names=_MPII_NAMES,
    parents=_parents(_MPII_NAMES, {
        "pelvis": None, "r_hip": "pelvis", "r_knee": "r_hip", "r_ankle": "r_knee",
        "l_hip": "pelvis", "l_knee": "l_hip", "l_ankle": "l_knee", "thorax": "pelvis",
        "upper_neck": "thorax", "head_top": "upper_neck",
        "r_shoulder": "thorax", "r_elbow": "r_shoulder", "r_wrist": "r_elbow",
        "l_shoulder": "thorax", "l_elbow": "l_shoulder", "l_wrist": "l_elbow",
    }),
)

#: COCO keypoints, 17 joints in the dataset's order (0 nose ... 16 r_ankle). COCO has no pelvis and its
#: drawing graph has cycles; the tree here is rooted at the nose, the face points hang from the nose
#: (eye -> ear), the shoulders from the nose and each hip from the shoulder on its side.
_COCO_NAMES = (
    "nose", "l_eye", "r_eye", "l_ear", "r_ear", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow",
    "l_wrist", "r_wrist", "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle",
)
_COCO_PARENTS: dict[str, str | None] = {"nose": None}
for _side in ("l", "r"):
    _COCO_PARENTS.update({
        f"{_side}_eye": "nose", f"{_side}_ear": f"{_side}_eye", f"{_side}_shoulder": "nose",
        f"{_side}_elbow": f"{_side}_shoulder", f"{_side}_wrist": f"{_side}_elbow",
        f"{_side}_hip": f"{_side}_shoulder", f"{_side}_knee": f"{_side}_hip", f"{_side}_ankle": f"{_side}_knee",
    })
COCO17 = Skeleton(name="coco17", joint_names=_COCO_NAMES, parents=_parents(_COCO_NAMES, _COCO_PARENTS))

#: MediaPipe BlazePose, 33 landmarks in MediaPipe's index order (0 nose, 1 l_eye_inner, ... 32 r_foot_index;
#: MediaPipe's ``left_``/``right_`` become ``l_``/``r_``, ``mouth_left`` becomes ``mouth_l``). Tree rooted at
#: the nose like COCO17, with the eye chain inner -> eye -> outer -> ear, hand points (pinky, index, thumb)
#: on the wrist and heel and foot_index on the ankle.
_BLAZEPOSE_NAMES = (
    "nose", "l_eye_inner", "l_eye", "l_eye_outer", "r_eye_inner", "r_eye", "r_eye_outer", "l_ear", "r_ear",
    "mouth_l", "mouth_r", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist",
    "l_pinky", "r_pinky", "l_index", "r_index", "l_thumb", "r_thumb", "l_hip", "r_hip", "l_knee", "r_knee",
    "l_ankle", "r_ankle", "l_heel", "r_heel", "l_foot_index", "r_foot_index",
)
_BLAZEPOSE_PARENTS: dict[str, str | None] = {"nose": None}
for _side in ("l", "r"):
    _BLAZEPOSE_PARENTS.update({
        f"{_side}_eye_inner": "nose", f"{_side}_eye": f"{_side}_eye_inner", f"{_side}_eye_outer": f"{_side}_eye",
        f"{_side}_ear": f"{_side}_eye_outer", f"mouth_{_side}": "nose", f"{_side}_shoulder": "nose",
        f"{_side}_elbow": f"{_side}_shoulder", f"{_side}_wrist": f"{_side}_elbow",
        f"{_side}_pinky": f"{_side}_wrist", f"{_side}_index": f"{_side}_wrist", f"{_side}_thumb": f"{_side}_wrist",
        f"{_side}_hip": f"{_side}_shoulder", f"{_side}_knee": f"{_side}_hip", f"{_side}_ankle": f"{_side}_knee",
        f"{_side}_heel": f"{_side}_ankle", f"{_side}_foot_index": f"{_side}_ankle",
    })
BLAZEPOSE33 = Skeleton(
    name="blazepose33", joint_names=_BLAZEPOSE_NAMES, parents=_parents(_BLAZEPOSE_NAMES, _BLAZEPOSE_PARENTS)
)

#: Total Capture's 21 joints (its ``gt_skel_gbl_pos`` names) with the parents of the dataset's skeleton:
#: a five-link spine Hips -> Spine -> Spine1 -> Spine2 -> Spine3 -> Neck -> Head; clavicles (``*Shoulder``)
#: on Spine3, then Arm (shoulder joint), ForeArm (elbow), Hand (wrist); UpLeg (hip), Leg (knee), Foot (ankle).
#: There is no head-top end site.
_TC_NAMES = (
    "Hips", "Spine", "Spine1", "Spine2", "Spine3", "Neck", "Head",
    "RightShoulder", "RightArm", "RightForeArm", "RightHand",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand",
    "RightUpLeg", "RightLeg", "RightFoot", "LeftUpLeg", "LeftLeg", "LeftFoot",
)
_TC_PARENTS: dict[str, str | None] = {
    "Hips": None, "Spine": "Hips", "Spine1": "Spine", "Spine2": "Spine1", "Spine3": "Spine2",
    "Neck": "Spine3", "Head": "Neck",
}
for _side in ("Right", "Left"):
    _TC_PARENTS.update({
        f"{_side}Shoulder": "Spine3", f"{_side}Arm": f"{_side}Shoulder", f"{_side}ForeArm": f"{_side}Arm",
        f"{_side}Hand": f"{_side}ForeArm", f"{_side}UpLeg": "Hips", f"{_side}Leg": f"{_side}UpLeg",
        f"{_side}Foot": f"{_side}Leg",
    })
TOTALCAPTURE21 = Skeleton(name="totalcapture21", joint_names=_TC_NAMES, parents=_parents(_TC_NAMES, _TC_PARENTS))

#: The 20-joint union of H36M and MPII that the official cross-view fusion code trains its 2D network on
#: (its ``union_joints``), in that code's order. Names: H36M17's for the 17 H36M joints, ``mpii_`` for the
#: three MPII-only ones. The official names, index by index: root, rhip, rkne, rank, lhip, lkne, lank, belly,
#: thorax (MPII's), neck (H36M's joint 8, our ``thorax``), upper neck (MPII), nose (H36M's joint 9, our
#: ``neck_nose``), head (H36M), head top (MPII), lsho, lelb, lwri, rsho, relb, rwri. MPII's pelvis, hips, knees,
#: ankles, shoulders, elbows and wrists share the H36M slots. The official code defines no tree for it; the
#: one here is H36M17's with each MPII-only joint hung from its nearest H36M joint (thorax, thorax, head).
_UNION_NAMES = (
    "pelvis", "r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle", "spine", "mpii_thorax",
    "thorax", "mpii_upper_neck", "neck_nose", "head", "mpii_head_top",
    "l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist",
)
_UNION_PARENTS: dict[str, str | None] = {
    name: (None if p < 0 else H36M17.joint_names[p]) for name, p in zip(H36M17.joint_names, H36M17.parents)
}
_UNION_PARENTS.update({"mpii_thorax": "thorax", "mpii_upper_neck": "thorax", "mpii_head_top": "head"})
H36M_MPII_UNION20 = Skeleton(
    name="h36m_mpii_union20", joint_names=_UNION_NAMES, parents=_parents(_UNION_NAMES, _UNION_PARENTS)
)

#: Every joint set defined here, by name.
SKELETONS: dict[str, Skeleton] = {
    s.name: s for s in (H36M17, MPII16, COCO17, BLAZEPOSE33, TOTALCAPTURE21, H36M_MPII_UNION20)
}


def get_skeleton(name: str) -> Skeleton:
    """The skeleton called ``name`` (see ``SKELETONS``); MvposeError naming the choices if unknown."""
    try:
        return SKELETONS[name]
    except KeyError as exc:
        raise MvposeError(f"unknown skeleton '{name}'; known: {', '.join(SKELETONS)}") from exc
