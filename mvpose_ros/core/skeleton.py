"""Skeletons as data: joint names and a parent tree; the Human3.6M 17-joint default."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mvpose_ros.errors import MvposeError

__all__ = ["Skeleton", "H36M17"]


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

    def index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError as exc:
            raise MvposeError(f"skeleton '{self.name}' has no joint '{name}'") from exc

    def bone_lengths(self, poses: np.ndarray) -> np.ndarray:
        """(..., J, 3) poses -> (..., E) bone lengths in the edge order."""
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
