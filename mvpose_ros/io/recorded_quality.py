"""Label-free quality of a recorded bag's 3D poses: read the evidence (``io.evidence``), assess it
(``core.evaluation.quality``), write the figures (``core.evaluation.quality_figures``) and quality.json.

A recording of the people graph (``/humans_3d/poses`` + ``/humans_3d/ids`` + ``/cam_<i>/people_2d``,
read by ``io.people_evidence``) also gets ``persons``: each track judged against its own detections
(``core.evaluation.people_quality``: the recorded association ``/humans_3d/detections`` where the
recording has it, else matched by reprojection; each run of a looping recording apart; with ``out``,
per-person overlays where the bags hold the images: ``people_f<set>_<camera>.png``). With
``detections='auto'`` its ``/human_pose_3d`` (the longest-tracked person) is judged the same way, against
the 2D people matched to it ('people_2d'), not against ``/cam_<i>/keypoints_2d_gt``, which in a scene of
several people holds person 0 only.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mvpose_ros.core.evaluation.people_quality import GATE_FRACTION, assess_people, person_evidence
from mvpose_ros.core.evaluation.quality import LIMB_JOINTS, assess, json_ready
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.core.skeleton import H36M17
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.evidence import OVERLAY_FRAMES, POSE_TOPIC, load_rig_from_bags, read_evidence, read_images
from mvpose_ros.io.people_evidence import read_people_evidence

__all__ = ["DETECTION_SOURCES", "assess_recording"]

#: ``detections`` choices: see ``io.evidence`` ('auto', 'bag', 'blazepose') and the module docstring.
DETECTION_SOURCES = ("auto", "bag", "blazepose", "people_2d")


def _people_2d_evidence(people: dict, rig: CameraRig, gate_fraction: float, min_confidence: float) -> dict:
    """``read_evidence``'s dict for ``/human_pose_3d`` judged against the 2D people matched to it per view."""
    poses = people["single_poses"]
    tracks = person_evidence([np.zeros(1, dtype=int)] * len(poses), [p[None] for p in poses],
                             people["single_people_2d"], rig, gate_fraction, min_confidence)
    J, V = poses.shape[1], len(rig)
    own = tracks.get(0, {"points": np.zeros((0, V, J, 2)), "confidence": np.zeros((0, V, J))})
    return {"rig": rig, "stamps": people["single_stamps"], "poses": poses, "points": own["points"],
            "confidence": own["confidence"], "images": {}, "source": "people_2d"}


def _persons_report(people: dict, rig: CameraRig, joints: Sequence[int] | None, min_confidence: float,
                    gate_fraction: float) -> dict:
    """The ``persons`` keys: the figures per track, or ``persons_unavailable`` saying what the bag lacks."""
    if people["missing"] is not None:
        return {"persons": None, "persons_per_frame_median": None, "persons_unavailable": people["missing"]}
    report = assess_people(people["ids"], people["poses"], people["people_2d"], rig, joints, min_confidence,
                           gate_fraction, people["taken"], people["runs"])
    return report | {"persons_unavailable": None, "people_sets": len(people["stamps"]),
                     "people_sets_without_ids": people["sets_without_ids"],
                     "people_2d_views": [rig[v].name for v in people["views_2d"]]}


def _with_people_figures(out: Path, bags: list[Path], rig: CameraRig, people: dict, evidence: dict,
                         gate_fraction: float, min_confidence: float) -> list[str]:
    """People overlays of ``OVERLAY_FRAMES`` sets where the bags hold their images (``--record-images`` or the
    played bag); for the 'people_2d' source also fills ``evidence['images']`` for the one-person overlays.
    """
    from mvpose_ros.core.evaluation.people_figures import write_people_figures

    stamps = [int(s) for s in people["stamps"]]
    busy = [s for s, ids in zip(stamps, people["ids"]) if len(ids)] or stamps  # sets with somebody in them
    picks = [busy[i] for i in np.linspace(0, len(busy) - 1, min(OVERLAY_FRAMES, len(busy))).astype(int)]
    images = read_images(bags, len(rig), set(picks)) if picks else {}
    views = {s: [images[s].get(v) for v in range(len(rig))] for s in picks if s in images}
    if evidence["source"] == "people_2d":
        single = {int(s): f for f, s in enumerate(evidence["stamps"])}
        evidence["images"] = {single[s]: v for s, v in views.items() if s in single}
    tracks = person_evidence(people["ids"], people["poses"], people["people_2d"], rig, gate_fraction, min_confidence,
                             people["taken"])
    return write_people_figures(out, rig, tracks, {stamps.index(s): v for s, v in views.items()})


def assess_recording(bag: Path, input_bag: Path | None = None, rig_path: Path | None = None,
                     detections: str = "auto", cache: Path | None = None, joints: str = "limbs",
                     min_confidence: float = 0.5, out: Path | None = None,
                     gate_fraction: float = GATE_FRACTION) -> dict:
    """The quality report (JSON-ready) of ``bag``'s poses; with ``out``, figures and quality.json written there.

    ``joints``: 'limbs' (the 12 limb joints) or 'all' for the pixel figures; ``gate_fraction``: the people
    match gate as a share of the larger image side. Raises MvposeError naming the bag, topic or field at fault.
    """
    if detections not in DETECTION_SOURCES:
        raise MvposeError(f"detections must be one of {list(DETECTION_SOURCES)}, got '{detections}'")
    bags = [bag] + ([input_bag] if input_bag is not None else [])
    rig = load_rig_from_bags(bags, rig_path)
    people = read_people_evidence(bag, len(rig), H36M17.num_joints)
    own_2d = people["missing"] is None and len(people["views_2d"]) == len(rig) and len(people["single_stamps"])
    if detections == "people_2d" and not own_2d:
        raise MvposeError(f"--detections people_2d: bag '{bag}' lacks {POSE_TOPIC} or a /cam_<i>/people_2d "
                          f"topic per camera ({people['missing'] or 'not every camera has people_2d messages'})")
    if detections == "people_2d" or (detections == "auto" and own_2d):
        evidence = _people_2d_evidence(people, rig, gate_fraction, min_confidence)
    else:
        evidence = read_evidence(bag, input_bag, rig_path, detections, cache,
                                 keep_stamps=OVERLAY_FRAMES if out is not None else 0)
    if evidence["poses"].shape[1] != H36M17.num_joints:
        raise MvposeError(f"bag '{bag}' topic {POSE_TOPIC}: poses have {evidence['poses'].shape[1]} joints, "
                          f"expected {H36M17.num_joints} (H36M17)")
    sel = LIMB_JOINTS if joints == "limbs" else None
    report = assess(evidence["poses"], evidence["points"], evidence["confidence"], evidence["rig"],
                    joints=sel, min_confidence=min_confidence)
    report.update(bag=str(bag), detections=evidence["source"], joints=joints)
    report.update(_persons_report(people, evidence["rig"], sel, min_confidence, gate_fraction))
    report = json_ready(report)
    if out is not None:
        from mvpose_ros.core.evaluation.quality_figures import write_quality_figures

        out.mkdir(parents=True, exist_ok=True)
        people_figures = ([] if people["missing"] is not None else
                          _with_people_figures(out, bags, rig, people, evidence, gate_fraction, min_confidence))
        report["figures"] = write_quality_figures(out, evidence) + people_figures
        (out / "quality.json").write_text(json.dumps(report, indent=2) + "\n")
    return report
