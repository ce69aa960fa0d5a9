"""Label-free quality of a recorded bag's 3D poses: read the evidence (``io.evidence``), assess it
(``core.evaluation.quality``), write the figures (``core.evaluation.quality_figures``) and quality.json.
"""

from __future__ import annotations

import json
from pathlib import Path

from mvpose_ros.core.evaluation.quality import LIMB_JOINTS, assess, json_ready
from mvpose_ros.core.skeleton import H36M17
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.evidence import OVERLAY_FRAMES, POSE_TOPIC, read_evidence

__all__ = ["assess_recording"]


def assess_recording(bag: Path, input_bag: Path | None = None, rig_path: Path | None = None,
                     detections: str = "auto", cache: Path | None = None, joints: str = "limbs",
                     min_confidence: float = 0.5, out: Path | None = None) -> dict:
    """The quality report (JSON-ready) of ``bag``'s poses; with ``out``, figures and quality.json written there.

    ``joints``: 'limbs' (the 12 limb joints) or 'all' for the pixel figures. Raises MvposeError naming the bag,
    topic or field at fault.
    """
    evidence = read_evidence(bag, input_bag, rig_path, detections, cache,
                             keep_stamps=OVERLAY_FRAMES if out is not None else 0)
    if evidence["poses"].shape[1] != H36M17.num_joints:
        raise MvposeError(f"bag '{bag}' topic {POSE_TOPIC}: poses have {evidence['poses'].shape[1]} joints, "
                          f"expected {H36M17.num_joints} (H36M17)")
    report = assess(evidence["poses"], evidence["points"], evidence["confidence"], evidence["rig"],
                    joints=LIMB_JOINTS if joints == "limbs" else None, min_confidence=min_confidence)
    report.update(bag=str(bag), detections=evidence["source"], joints=joints)
    report = json_ready(report)
    if out is not None:
        from mvpose_ros.core.evaluation.quality_figures import write_quality_figures

        out.mkdir(parents=True, exist_ok=True)
        report["figures"] = write_quality_figures(out, evidence)
        (out / "quality.json").write_text(json.dumps(report, indent=2) + "\n")
    return report
