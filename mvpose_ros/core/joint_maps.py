"""Joint maps: convert keypoints of one joint set into another (mostly into H36M17) as data.

A ``JointMap`` lists, for each target joint, the source joints it is made of with weights that sum to 1
(an affine combination, so a map commutes with translation, rotation and scale, in 2D and 3D alike).
It is applied as one ``(Jt, Js)`` weight matrix; a NaN source joint makes every target joint that uses it
NaN, a target joint with no source is NaN with confidence 0, and the confidence of a composite joint is the
minimum over its sources (a composite is no more reliable than its weakest part).

Mapping choices into H36M17 (measured numbers are from the shared H36M mocap clips, S1 and S11 motion):

MPII16 -> H36M17
    Legs, arms, pelvis and thorax: MPII's joints of the same name. spine = mean(pelvis, thorax): H36M's
    spine lies at 0.475 of the pelvis->thorax segment, 3 to 7 cm (mean) off its midpoint. head = head_top.
    neck_nose = mean(upper_neck, head_top): H36M's neck_nose sits at nose height inside the head, 115 mm
    below the head-top end site, roughly half way between the chin (MPII's upper neck) and the crown.
COCO17 -> H36M17
    Legs and arms: the same joints. pelvis = mean(l_hip, r_hip), exact for H36M (its pelvis is the hip
    midpoint to < 0.1 mm). thorax = mean(l_shoulder, r_shoulder): 5 cm (mean) from H36M's thorax, which sits
    above the shoulder line; extrapolating along the torso (hip midpoint + 1.1 x (shoulder midpoint - hip
    midpoint)) gets within 2 cm but would make the thorax depend on the hips, lost whenever they leave the
    image. spine = mean(pelvis, thorax) as above,
    i.e. 1/4 of each hip and shoulder. neck_nose = nose (the official cross-view fusion code calls H36M's
    joint 9 'nose'). head = mean(l_eye, r_eye, l_ear, r_ear): COCO has no crown, so this is the centre of the
    head at eye level, several cm below H36M's head-top end site (mind it when a limb prior for the
    neck_nose-head bone is applied to COCO-derived joints).
BLAZEPOSE33 -> H36M17
    As COCO17, with BlazePose's joints of the same names (its hand, mouth, inner/outer eye and foot points
    are not used).
TOTALCAPTURE21 -> H36M17
    As in the Total Capture loader of the cross-view fusion authors' follow-up code: pelvis = Hips, hips =
    UpLeg, knees = Leg, ankles = Foot, spine = Spine, thorax = Neck, neck_nose = Head, shoulders = Arm,
    elbows = ForeArm, wrists = Hand. head has no source (Total Capture has no head-top site): NaN.
H36M_MPII_UNION20 -> H36M17
    Selection of the 17 H36M joints. MPII16 and H36M17 -> H36M_MPII_UNION20 place each joint in its union
    slot (MPII's thorax, upper_neck and head_top in the ``mpii_`` slots) and leave the others NaN, as the
    official code fills its 20-joint targets.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mvpose_ros.core.skeleton import (
    BLAZEPOSE33,
    COCO17,
    H36M17,
    H36M_MPII_UNION20,
    MPII16,
    TOTALCAPTURE21,
    Skeleton,
    get_skeleton,
)
from mvpose_ros.errors import MvposeError

__all__ = [
    "JointMap",
    "MPII16_TO_H36M17",
    "COCO17_TO_H36M17",
    "BLAZEPOSE33_TO_H36M17",
    "TOTALCAPTURE21_TO_H36M17",
    "UNION20_TO_H36M17",
    "MPII16_TO_UNION20",
    "H36M17_TO_UNION20",
    "JOINT_MAPS",
    "get_joint_map",
    "to_h36m17",
]

_WEIGHT_SUM_TOLERANCE = 1e-9


@dataclass(frozen=True)
class JointMap:
    """For each target joint, the ``(source index, weight)`` pairs it is the weighted mean of.

    ``sources[t]`` is empty for a target joint that no source joint gives (it comes out NaN). Weights of
    a non-empty entry must sum to 1. Raises MvposeError on a malformed table.
    """

    source: Skeleton
    target: Skeleton
    sources: tuple[tuple[tuple[int, float], ...], ...]

    def __post_init__(self) -> None:
        table = tuple(tuple((int(i), float(w)) for i, w in entry) for entry in self.sources)
        object.__setattr__(self, "sources", table)
        label = f"joint map {self.source.name} -> {self.target.name}"
        if len(table) != self.target.num_joints:
            raise MvposeError(f"{label}: {len(table)} entries, target has {self.target.num_joints} joints")
        for t, entry in enumerate(table):
            name = self.target.joint_names[t]
            if any(not 0 <= i < self.source.num_joints for i, _ in entry):
                raise MvposeError(f"{label}: joint '{name}' uses a source index out of range")
            if len({i for i, _ in entry}) != len(entry):
                raise MvposeError(f"{label}: joint '{name}' lists a source joint twice")
            weights = [w for _, w in entry]
            if entry and (not np.all(np.isfinite(weights)) or abs(sum(weights) - 1.0) > _WEIGHT_SUM_TOLERANCE):
                raise MvposeError(f"{label}: weights of joint '{name}' must be finite and sum to 1, got {weights}")
            if any(w == 0.0 for w in weights):
                raise MvposeError(f"{label}: joint '{name}' lists a source with weight 0")

    @classmethod
    def from_names(
        cls, source: Skeleton, target: Skeleton, table: Mapping[str, Mapping[str, float] | str]
    ) -> JointMap:
        """Build a map from ``{target joint: {source joint: weight}}``; a plain string means weight 1.

        Target joints left out of ``table`` get no source. Raises MvposeError on unknown names.
        """
        unknown = [name for name in table if name not in target.joint_names]
        if unknown:
            raise MvposeError(f"joint map {source.name} -> {target.name}: unknown target joints {unknown}")
        entries = []
        for name in target.joint_names:
            spec = table.get(name, {})
            spec = {spec: 1.0} if isinstance(spec, str) else spec
            entries.append(tuple((source.index(s), float(w)) for s, w in spec.items()))
        return cls(source, target, tuple(entries))

    @classmethod
    def by_name(
        cls, source: Skeleton, target: Skeleton, renames: Mapping[str, str | None] | None = None
    ) -> JointMap:
        """Select joints that share a name; ``renames`` {target: source or None} overrides single joints.

        Target joints with no source of their name (or renamed to None) get no source.
        """
        renames = dict(renames or {})
        table: dict[str, str] = {}
        for name in target.joint_names:
            src = renames.get(name, name)
            if src is not None and src in source.joint_names:
                table[name] = src
        return cls.from_names(source, target, table)

    @cached_property
    def weights(self) -> np.ndarray:
        """(Jt, Js) weight matrix; row t is all zeros when target joint t has no source."""
        matrix = np.zeros((self.target.num_joints, self.source.num_joints))
        for t, entry in enumerate(self.sources):
            for i, w in entry:
                matrix[t, i] = w
        matrix.setflags(write=False)
        return matrix

    @cached_property
    def _uses(self) -> np.ndarray:
        """(Jt, Js) bool: which source joints each target joint depends on."""
        uses = self.weights != 0.0
        uses.setflags(write=False)
        return uses

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Map (..., Js, D) points (D = 2 or 3, any units) to (..., Jt, D); NaN where a used source is not finite."""
        points = np.asarray(points, dtype=np.float64)
        if points.ndim < 2 or points.shape[-2] != self.source.num_joints:
            raise MvposeError(
                f"joint map {self.source.name} -> {self.target.name}: points must be (..., "
                f"{self.source.num_joints}, D), got shape {points.shape}"
            )
        # a point is missing when any coordinate is NaN or inf (inf * 0 would be NaN); the sum over the
        # coordinates is non-finite exactly then, and a matrix-vector product is the fast way to take it
        missing = ~np.isfinite(points @ np.ones(points.shape[-1]))  # (..., Js)
        no_source = ~self._uses.any(axis=1)  # (Jt,)
        if not missing.any():
            mapped = self.weights @ points  # (Jt, Js) @ (..., Js, D) -> (..., Jt, D)
            mapped[..., no_source, :] = np.nan
            return mapped
        mapped = self.weights @ np.where(missing[..., None], 0.0, points)
        unusable = (missing.astype(np.float64) @ self._uses.T.astype(np.float64)) > 0  # (..., Jt)
        return np.where((unusable | no_source)[..., None], np.nan, mapped)

    def apply_confidences(self, confidences: np.ndarray) -> np.ndarray:
        """Map (..., Js) confidences to (..., Jt): minimum over each joint's sources, 0 with no source.

        A NaN confidence counts as 0.
        """
        conf = np.asarray(confidences, dtype=np.float64)
        if conf.ndim < 1 or conf.shape[-1] != self.source.num_joints:
            raise MvposeError(
                f"joint map {self.source.name} -> {self.target.name}: confidences must be (..., "
                f"{self.source.num_joints}), got shape {conf.shape}"
            )
        conf = np.nan_to_num(conf, nan=0.0)
        spread = np.where(self._uses, conf[..., None, :], np.inf)  # (..., Jt, Js)
        out = spread.min(axis=-1)
        out[..., ~self._uses.any(axis=1)] = 0.0
        return out

    def __call__(
        self, points: np.ndarray, confidences: np.ndarray | None = None
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """``apply(points)``, or ``(apply(points), confidences)`` when confidences (..., Js) are given.

        With confidences, a target joint whose point comes out NaN gets confidence 0.
        """
        mapped = self.apply(points)
        if confidences is None:
            return mapped
        conf = self.apply_confidences(confidences)
        if conf.shape != mapped.shape[:-1]:
            raise MvposeError(
                f"joint map {self.source.name} -> {self.target.name}: confidences {np.shape(confidences)} do "
                f"not match points {np.shape(points)}"
            )
        return mapped, np.where(np.isnan(mapped).any(axis=-1), 0.0, conf)


_HALF = 0.5
_QUARTER = 0.25
_LIMBS = tuple(f"{s}_{j}" for s in ("l", "r") for j in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist"))

MPII16_TO_H36M17 = JointMap.from_names(MPII16, H36M17, {
    **{j: j for j in _LIMBS},
    "pelvis": "pelvis",
    "spine": {"pelvis": _HALF, "thorax": _HALF},
    "thorax": "thorax",
    "neck_nose": {"upper_neck": _HALF, "head_top": _HALF},
    "head": "head_top",
})


def _face_body_map(source: Skeleton) -> JointMap:
    """COCO-style detector joints -> H36M17 (shared by COCO17 and BlazePose33, which use the same names)."""
    hips = {"l_hip": _HALF, "r_hip": _HALF}
    return JointMap.from_names(source, H36M17, {
        **{j: j for j in _LIMBS},
        "pelvis": hips,
        "spine": {"l_hip": _QUARTER, "r_hip": _QUARTER, "l_shoulder": _QUARTER, "r_shoulder": _QUARTER},
        "thorax": {"l_shoulder": _HALF, "r_shoulder": _HALF},
        "neck_nose": "nose",
        "head": {"l_eye": _QUARTER, "r_eye": _QUARTER, "l_ear": _QUARTER, "r_ear": _QUARTER},
    })


COCO17_TO_H36M17 = _face_body_map(COCO17)
BLAZEPOSE33_TO_H36M17 = _face_body_map(BLAZEPOSE33)

TOTALCAPTURE21_TO_H36M17 = JointMap.from_names(TOTALCAPTURE21, H36M17, {
    "pelvis": "Hips",
    "r_hip": "RightUpLeg", "r_knee": "RightLeg", "r_ankle": "RightFoot",
    "l_hip": "LeftUpLeg", "l_knee": "LeftLeg", "l_ankle": "LeftFoot",
    "spine": "Spine", "thorax": "Neck", "neck_nose": "Head",
    "l_shoulder": "LeftArm", "l_elbow": "LeftForeArm", "l_wrist": "LeftHand",
    "r_shoulder": "RightArm", "r_elbow": "RightForeArm", "r_wrist": "RightHand",
})

UNION20_TO_H36M17 = JointMap.by_name(H36M_MPII_UNION20, H36M17)
H36M17_TO_UNION20 = JointMap.by_name(H36M17, H36M_MPII_UNION20)
MPII16_TO_UNION20 = JointMap.by_name(
    MPII16,
    H36M_MPII_UNION20,
    {"thorax": None, "mpii_thorax": "thorax", "mpii_upper_neck": "upper_neck", "mpii_head_top": "head_top"},
)

#: Every map defined here, keyed by (source name, target name).
JOINT_MAPS: dict[tuple[str, str], JointMap] = {
    (m.source.name, m.target.name): m
    for m in (
        MPII16_TO_H36M17,
        COCO17_TO_H36M17,
        BLAZEPOSE33_TO_H36M17,
        TOTALCAPTURE21_TO_H36M17,
        UNION20_TO_H36M17,
        H36M17_TO_UNION20,
        MPII16_TO_UNION20,
    )
}


def get_joint_map(source: str | Skeleton, target: str | Skeleton = H36M17) -> JointMap:
    """The map between two joint sets (by skeleton or name); identity when they are the same.

    Raises MvposeError naming the pair when no map is defined.
    """
    src = get_skeleton(source) if isinstance(source, str) else source
    dst = get_skeleton(target) if isinstance(target, str) else target
    if src == dst:
        return JointMap(src, dst, tuple(((j, 1.0),) for j in range(src.num_joints)))
    try:
        return JOINT_MAPS[(src.name, dst.name)]
    except KeyError as exc:
        known = ", ".join(f"{a}->{b}" for a, b in JOINT_MAPS)
        raise MvposeError(f"no joint map from '{src.name}' to '{dst.name}'; known: {known}") from exc


def to_h36m17(
    points: np.ndarray, source: str | Skeleton, confidences: np.ndarray | None = None
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Convert (..., Js, D) points of joint set ``source`` (and optional (..., Js) confidences) to H36M17."""
    return get_joint_map(source, H36M17)(points, confidences)
