"""Limb-length priors learnt from 3D ground truth read from files: motion clips and bags' ground truth."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mvpose_ros.errors import MvposeError

__all__ = ["collect_poses", "learn_priors"]


def collect_poses(motions: Sequence[str], bags: Sequence[str]) -> np.ndarray:
    """(F, 17, 3) metres pooled from motion clips and bag ground truth."""
    from mvpose_ros.io.bag_reader import BagReader
    from mvpose_ros.io.synthetic import load_motion

    poses = [load_motion(path).joints for path in motions]
    for bag in bags:
        with BagReader(bag) as reader:
            truth = [f.joints_3d for f in reader.frames(images=False) if f.joints_3d is not None]
        if not truth:
            raise MvposeError(f"bag '{bag}' holds no /human_pose_3d/ground_truth")
        poses.append(np.stack(truth))
    if not poses:
        raise MvposeError("give at least one --motion file or --bag")
    return np.concatenate(poses)


def learn_priors(motions: Sequence[str], bags: Sequence[str], out: str, min_std: float = 0.0) -> int:
    """Learn the priors from every pose of ``motions`` and ``bags``, save them to ``out``; the pose count."""
    from mvpose_ros.core.pose3d.limb_priors import LimbPriors

    poses = collect_poses(motions, bags)
    priors = LimbPriors.from_poses(poses, source=", ".join([*motions, *bags])).with_min_std(min_std)
    priors.save(out)
    return len(poses)
