"""Limb-length priors: mean and spread of every bone of a skeleton, in metres, with per-subject overrides.

The pictorial structure model scores a candidate limb by how far its length is from the prior. Priors
come from training poses (``from_poses``), from the shared Human3.6M bone-length file
(``from_bone_length_file``, training subjects only by default), or from a YAML file (``load``/``save``).
The shipped default, ``LimbPriors.default()``, is the package file ``mvpose_ros/data/limb_priors_h36m.yaml``
(``config/limb_priors_h36m.yaml`` is an identical copy for ROS launch files): the mean over the H36M
training subjects with an override for each subject of the bone-length file.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

import numpy as np
import yaml

from mvpose_ros.core.skeleton import H36M17, SKELETONS, Skeleton, get_skeleton
from mvpose_ros.errors import MvposeError

__all__ = ["LimbPriors", "TRAINING_SUBJECTS", "TEST_SUBJECTS", "DEFAULT_PRIORS_RESOURCE"]

#: Human3.6M's standard split (protocol 1): train on these, test on S9 and S11.
TRAINING_SUBJECTS = ("S1", "S5", "S6", "S7", "S8")
TEST_SUBJECTS = ("S9", "S11")
#: The shipped default priors, relative to the ``mvpose_ros`` package.
DEFAULT_PRIORS_RESOURCE = "data/limb_priors_h36m.yaml"

_UNIT_SCALE = {"m": 1.0, "mm": 1e-3}
_MAX_HUMAN_BONE_M = 3.0  # a longer mean bone means the input was not in metres
_YAML_DECIMALS = 6  # micrometres


def _edge_vector(values: object, num_edges: int, what: str, positive: bool) -> np.ndarray:
    array = np.array(values, dtype=np.float64)
    if array.shape != (num_edges,):
        raise MvposeError(f"limb priors: {what} must have shape ({num_edges},), got {array.shape}")
    bad = ~np.isfinite(array) | ((array <= 0) if positive else (array < 0))
    if bad.any():
        raise MvposeError(f"limb priors: {what} must be finite and {'> 0' if positive else '>= 0'}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class LimbPriors:
    """Bone-length priors of ``skeleton``: ``lengths`` (E,) and ``std`` (E,) metres, in ``skeleton.edges`` order.

    ``subjects`` maps a subject name to its own (E,) lengths (used by ``for_subject``); ``source`` says
    where the numbers came from. Raises MvposeError on wrong shapes or non-positive lengths.
    """

    skeleton: Skeleton
    lengths: np.ndarray
    std: np.ndarray
    subjects: Mapping[str, np.ndarray] = field(default_factory=dict)
    source: str = ""

    def __post_init__(self) -> None:
        num_edges = len(self.skeleton.edges)
        object.__setattr__(self, "lengths", _edge_vector(self.lengths, num_edges, "lengths", positive=True))
        object.__setattr__(self, "std", _edge_vector(self.std, num_edges, "std", positive=False))
        subjects = {
            str(name): _edge_vector(values, num_edges, f"lengths of subject '{name}'", positive=True)
            for name, values in dict(self.subjects).items()
        }
        object.__setattr__(self, "subjects", subjects)

    @property
    def edge_names(self) -> list[str]:
        return self.skeleton.edge_names

    def length(self, edge: str) -> float:
        """Mean length (m) of the edge called 'parent-child'."""
        return float(self.lengths[self.skeleton.edge_index(edge)])

    def for_subject(self, name: str) -> LimbPriors:
        """These priors with ``name``'s own lengths when the priors hold them, else unchanged (same std)."""
        if name not in self.subjects:
            return self
        return replace(self, lengths=self.subjects[name], source=f"{self.source} [subject {name}]".strip())

    def with_min_std(self, floor: float) -> LimbPriors:
        """A copy whose std is at least ``floor`` metres (rigid mocap skeletons give near-zero spreads)."""
        if not np.isfinite(floor) or floor < 0:
            raise MvposeError(f"limb priors: min std must be finite and >= 0, got {floor}")
        return replace(self, std=np.maximum(self.std, floor))

    @classmethod
    def from_poses(cls, poses: np.ndarray, skeleton: Skeleton = H36M17, source: str = "poses") -> LimbPriors:
        """Mean and standard deviation (ddof 0) of every bone over (F, J, 3) poses in metres, NaN-aware.

        Any leading shape (..., J, 3) is pooled. Raises MvposeError when a bone has no finite frame, or when
        a mean bone is longer than 3 m (the poses are then most likely in millimetres).
        """
        lengths = skeleton.bone_lengths(poses).reshape(-1, len(skeleton.edges))
        valid = np.isfinite(lengths)
        counts = valid.sum(axis=0)
        if (counts == 0).any():
            edge = skeleton.edge_names[int(np.argmin(counts))]
            raise MvposeError(f"limb priors from poses: bone '{edge}' has no frame with both ends finite")
        filled = np.where(valid, lengths, 0.0)
        mean = filled.sum(axis=0) / counts
        std = np.sqrt(np.where(valid, (lengths - mean) ** 2, 0.0).sum(axis=0) / counts)
        if (mean > _MAX_HUMAN_BONE_M).any():
            edge = skeleton.edge_names[int(np.argmax(mean))]
            raise MvposeError(
                f"limb priors from poses: bone '{edge}' is {mean.max():.1f} m long on average; poses must be in metres"
            )
        return cls(skeleton, mean, std, source=f"{source}: {lengths.shape[0]} frames")

    @classmethod
    def from_bone_length_file(
        cls,
        path: str | Path,
        subjects: Sequence[str] = TRAINING_SUBJECTS,
        *,
        strict: bool = False,
        include_overrides: bool = True,
    ) -> LimbPriors:
        """Priors from a bone-length JSON (``units``, ``joint_order``, ``parents``, ``per_subject``).

        lengths = mean over ``subjects`` (default: the H36M training subjects, never S9/S11), std = their
        sample standard deviation (ddof 1; 0 with one subject). Requested subjects absent from the file are
        skipped (the shared H36M file has no S6) unless ``strict``. With ``include_overrides`` every subject
        of the file becomes a ``for_subject`` override. Values in mm are converted to metres.
        Raises MvposeError naming the file and the field, subject or edge at fault.
        """
        path = Path(path)
        where = f"bone-length file {path}"
        data = _read_mapping(path, where, "JSON", ("units", "joint_order", "parents", "per_subject"))
        scale = _unit_scale(data["units"], where)
        skeleton = _skeleton_from_fields(path.stem, data["joint_order"], data["parents"], where)
        per_subject = data["per_subject"]
        if not isinstance(per_subject, dict) or not per_subject:
            raise MvposeError(f"{where}: field 'per_subject' must be a non-empty object")
        table = {
            str(name): scale * _read_edges(values, skeleton, f"{where}: subject '{name}'", True)
            for name, values in per_subject.items()
        }
        chosen = [s for s in subjects if s in table]
        absent = [s for s in subjects if s not in table]
        if absent and strict:
            raise MvposeError(f"{where}: no subject {absent} (has {sorted(table)})")
        if not chosen:
            raise MvposeError(f"{where}: none of the subjects {list(subjects)} (has {sorted(table)})")
        stacked = np.stack([table[s] for s in chosen])
        std = stacked.std(axis=0, ddof=1) if len(chosen) > 1 else np.zeros(stacked.shape[1])
        note = f" (absent: {', '.join(absent)})" if absent else ""
        source = f"{path.name}: mean of {', '.join(chosen)}{note}; std over subjects (ddof 1)"
        return cls(skeleton, stacked.mean(axis=0), std, table if include_overrides else {}, source)

    def save(self, path: str | Path) -> None:
        """Write YAML: skeleton, units, source, then ``lengths``/``std``/``subjects`` keyed by 'parent-child'.

        Values are rounded to micrometres. The joint names and parents are written too when the skeleton
        is not one of ``SKELETONS``.
        """
        path = Path(path)
        names = self.edge_names

        def by_edge(values: np.ndarray) -> dict[str, float]:
            return {e: round(float(v), _YAML_DECIMALS) for e, v in zip(names, values)}

        doc: dict[str, object] = {"skeleton": self.skeleton.name}
        if SKELETONS.get(self.skeleton.name) != self.skeleton:
            doc["joint_names"] = list(self.skeleton.joint_names)
            doc["parents"] = list(self.skeleton.parents)
        doc.update({"units": "m", "source": self.source, "lengths": by_edge(self.lengths), "std": by_edge(self.std)})
        if self.subjects:
            doc["subjects"] = {name: by_edge(values) for name, values in self.subjects.items()}
        header = (
            f"# Limb-length priors of skeleton '{self.skeleton.name}', metres, keyed by bone 'parent-child'.\n"
            "# lengths/std: the prior; subjects: per-subject lengths for LimbPriors.for_subject.\n"
        )
        try:
            path.write_text(header + yaml.safe_dump(doc, sort_keys=False, width=120), encoding="utf-8")
        except OSError as exc:
            raise MvposeError(f"limb priors file {path}: cannot write ({exc})") from exc

    @classmethod
    def load(cls, path: str | Path) -> LimbPriors:
        """Read priors written by ``save`` (``units`` may be m or mm). Raises MvposeError naming file and edge."""
        path = Path(path)
        where = f"limb priors file {path}"
        doc = _read_mapping(path, where, "YAML", ("skeleton", "lengths", "std"))
        name = str(doc["skeleton"])
        if "joint_names" in doc or "parents" in doc:
            skeleton = _skeleton_from_fields(name, doc.get("joint_names"), doc.get("parents"), where)
        else:
            try:
                skeleton = get_skeleton(name)
            except MvposeError as exc:
                raise MvposeError(f"{where}: field 'skeleton': {exc}") from exc
        scale = _unit_scale(doc.get("units", "m"), where)
        lengths = scale * _read_edges(doc["lengths"], skeleton, f"{where}: field 'lengths'", True)
        std = scale * _read_edges(doc["std"], skeleton, f"{where}: field 'std'", False)
        subjects_doc = doc.get("subjects") or {}
        if not isinstance(subjects_doc, dict):
            raise MvposeError(f"{where}: field 'subjects' must be a mapping of subject -> lengths")
        subjects = {
            str(s): scale * _read_edges(v, skeleton, f"{where}: subject '{s}'", True) for s, v in subjects_doc.items()
        }
        return cls(skeleton, lengths, std, subjects, str(doc.get("source", path.name)))

    @classmethod
    def default(cls) -> LimbPriors:
        """The shipped H36M priors (training-subject mean, per-subject overrides), from the installed package."""
        resource = resources.files("mvpose_ros").joinpath(DEFAULT_PRIORS_RESOURCE)
        with resources.as_file(resource) as path:
            return cls.load(path)


def _read_mapping(path: Path, where: str, kind: str, required: tuple[str, ...]) -> dict:
    """The top-level mapping of a JSON or YAML file (safe loader), with its required fields present."""
    try:
        text = path.read_text(encoding="utf-8")
        doc = json.loads(text) if kind == "JSON" else yaml.safe_load(text)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, yaml.YAMLError) as exc:
        raise MvposeError(f"{where}: cannot read {kind} ({exc})") from exc
    if not isinstance(doc, dict):
        raise MvposeError(f"{where}: top level must be a mapping")
    for key in required:
        if key not in doc:
            raise MvposeError(f"{where}: missing field '{key}'")
    return doc


def _unit_scale(units: object, where: str) -> float:
    if not isinstance(units, str) or units not in _UNIT_SCALE:
        raise MvposeError(f"{where}: field 'units' must be one of {sorted(_UNIT_SCALE)}, got {units!r}")
    return _UNIT_SCALE[str(units)]


def _skeleton_from_fields(name: str, joint_names: object, parents: object, where: str) -> Skeleton:
    """The registered skeleton these fields describe, else a new one; MvposeError on malformed fields."""
    if not isinstance(joint_names, list) or not isinstance(parents, list):
        raise MvposeError(f"{where}: fields 'joint_names'/'joint_order' and 'parents' must be lists")
    try:
        skeleton = Skeleton(name, tuple(str(n) for n in joint_names), tuple(int(p) for p in parents))
    except (TypeError, ValueError, OverflowError) as exc:
        raise MvposeError(f"{where}: bad skeleton ({exc})") from exc
    for known in SKELETONS.values():
        if known.joint_names == skeleton.joint_names and known.parents == skeleton.parents:
            return known
    return skeleton


def _read_edges(values: object, skeleton: Skeleton, where: str, positive: bool) -> np.ndarray:
    """A {'parent-child': number} mapping -> (E,) array in edge order; every edge exactly once."""
    if not isinstance(values, dict):
        raise MvposeError(f"{where}: must be a mapping of 'parent-child' -> length")
    names = skeleton.edge_names
    for key in values:
        if key not in names:
            raise MvposeError(f"{where}: unknown edge '{key}' for skeleton '{skeleton.name}' (edges: {names})")
    out = np.empty(len(names))
    for e, edge in enumerate(names):
        if edge not in values:
            raise MvposeError(f"{where}: missing edge '{edge}'")
        value = values[edge]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise MvposeError(f"{where}: edge '{edge}' must be a number, got {value!r}")
        value = float(value) if abs(value) < 1e300 else math.inf  # a huge int would overflow float()
        if not np.isfinite(value) or (value <= 0 if positive else value < 0):
            raise MvposeError(f"{where}: edge '{edge}' must be finite and {'> 0' if positive else '>= 0'}, got {value}")
        out[e] = value
    return out
