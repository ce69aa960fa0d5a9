"""``mvpose lift`` on files: a lift .npz (and optionally a calibration file) in, a .npz of 3D joints out.

The arrays' meaning and checks live in ``core.pose3d.lift``; this module reads, picks the limb priors,
writes the output and reports timing and, when the input has ground truth, the MPJPE.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from mvpose_ros.core.safe_load import load_npz
from mvpose_ros.errors import MvposeError

__all__ = ["select_priors", "lift_file"]


def select_priors(limb_prior: str | None, subject: str | None, skeleton):
    """The limb priors: a priors YAML or bone-length JSON, else the shipped H36M ones; one subject's if asked."""
    from mvpose_ros.core.pose3d.limb_priors import LimbPriors

    if limb_prior:
        path = Path(limb_prior)
        priors = LimbPriors.from_bone_length_file(path) if path.suffix == ".json" else LimbPriors.load(path)
    elif skeleton.name == "h36m17":
        priors = LimbPriors.default()
    else:
        raise MvposeError(f"skeleton '{skeleton.name}' has no shipped limb priors: give --limb-prior")
    if subject:
        if subject not in priors.subjects:
            raise MvposeError(f"option --subject: the priors hold no subject '{subject}' "
                              f"(have {', '.join(sorted(priors.subjects)) or 'none'})")
        priors = priors.for_subject(subject)
    return priors


def _finite_or_none(value: float) -> float | None:
    return round(float(value), 3) if np.isfinite(value) else None


def lift_file(input_path: str, out: str, options, calibration: str | None = None, limb_prior: str | None = None,
              subject: str | None = None) -> dict:
    """Lift ``input_path`` with ``options`` (``LiftOptions``), write ``out``; the report ``mvpose lift --json`` prints.

    Report keys: method, frames, seconds (reading, lifting, writing), compute_seconds (lifting), frames_per_second,
    output, and mpjpe_mm / mpjpe_mm_median / mpjpe_mm_per_joint when the input has ground truth.
    """
    from mvpose_ros.core.pose3d.lift import UNITS, lift, lift_input

    start = time.perf_counter()
    rig = None
    if calibration:
        from mvpose_ros.core.calibration import load_rig

        rig = load_rig(calibration)
    inp = lift_input(load_npz(input_path, "input"), source=f"input {input_path}", rig=rig)
    priors = None if options.method == "triangulate" else select_priors(limb_prior, subject, inp.skeleton)
    result = lift(inp, options, priors)
    scale = UNITS[inp.unit]
    try:
        np.savez(out, keypoints_3d=result.keypoints_3d / scale, scores=result.scores.astype(np.float32),
                 keypoints_3d_std=result.std / scale, joint_names=np.array(inp.skeleton.joint_names),
                 world_unit=np.array(inp.unit), method=np.array(options.method))
    except OSError as exc:
        raise MvposeError(f"output {out}: cannot write ({exc})") from exc
    seconds = time.perf_counter() - start
    report = {"method": options.method, "frames": inp.num_frames, "seconds": round(seconds, 4),
              "compute_seconds": round(result.seconds, 4),
              "frames_per_second": round(inp.num_frames / seconds, 2) if seconds > 0 else None,
              "output": str(out)}
    if inp.keypoints_3d_gt is not None:
        from mvpose_ros.core.evaluation.metrics import mpjpe, mpjpe_per_joint

        report["mpjpe_mm"] = _finite_or_none(1000 * mpjpe(result.keypoints_3d, inp.keypoints_3d_gt))
        errors = np.linalg.norm(result.keypoints_3d - inp.keypoints_3d_gt, axis=-1)
        errors = errors[np.isfinite(errors)]
        report["mpjpe_mm_median"] = _finite_or_none(1000 * np.median(errors)) if errors.size else None
        per_joint = mpjpe_per_joint(result.keypoints_3d, inp.keypoints_3d_gt)
        names = inp.skeleton.joint_names
        report["mpjpe_mm_per_joint"] = {n: _finite_or_none(1000 * e) for n, e in zip(names, per_joint)}
    return report
