"""Limb-length priors learnt from 3D ground truth read from files: motion clips and bags' ground truth.

Bags may be given as folders (every bag below them). With a split ('train' | 'test'), only the frames of
that standard split count (``core.evaluation.splits``: H36M by subject, Total Capture by subject and
sequence); each frame's dataset is ``dataset`` or, by default, what its metadata's ``source`` names.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mvpose_ros.errors import MvposeError

__all__ = ["collect_poses", "learn_priors"]


def _bag_poses(bag, split: str | None, dataset: str | None) -> np.ndarray | None:
    """(F, 17, 3) ground truth of one bag's frames in ``split`` (all without one), None when it has none."""
    from mvpose_ros.core.evaluation.splits import dataset_of, split_of
    from mvpose_ros.io.bag_reader import BagReader

    truth = []
    with BagReader(bag) as reader:
        for frame in reader.frames(images=False):
            if frame.joints_3d is None:
                continue
            if split is not None:
                kind = dataset or dataset_of(frame.metadata)
                if kind is None:
                    raise MvposeError(f"bag '{bag}': option --split needs the dataset; its metadata 'source' "
                                      f"({frame.metadata.get('source', 'none')!r}) names none, give --dataset")
                labels = (frame.metadata.get("subject", "") or bag.name, frame.metadata.get("action", "") or bag.name)
                if split_of(kind, *labels) != split:
                    continue
            truth.append(frame.joints_3d)
    return np.stack(truth) if truth else None


def collect_poses(motions: Sequence[str], bags: Sequence[str], split: str | None = None,
                  dataset: str | None = None) -> np.ndarray:
    """(F, 17, 3) metres pooled from motion clips and bag ground truth (bags or folders of bags).

    Raises MvposeError for a bag with no ground truth (no split), no pose in the split, or no source.
    """
    from mvpose_ros.core.evaluation.splits import SPLIT_DATASETS, SPLITS, describe_split
    from mvpose_ros.io.bag_evaluation import find_bags
    from mvpose_ros.io.synthetic import load_motion

    if split is not None and split not in SPLITS:
        raise MvposeError(f"option --split must be one of {list(SPLITS)}, got '{split}'")
    if dataset is not None and dataset not in SPLIT_DATASETS:
        raise MvposeError(f"option --dataset must be one of {list(SPLIT_DATASETS)}, got '{dataset}'")
    if split is not None and motions:
        raise MvposeError("option --split selects bag frames; motion clips (--motion) carry no subject labels")
    poses = [load_motion(path).joints for path in motions]
    found = [b for path in bags for b in find_bags(path)]
    for bag in found:
        truth = _bag_poses(bag, split, dataset)
        if truth is None and split is None:
            raise MvposeError(f"bag '{bag}' holds no /human_pose_3d/ground_truth")
        if truth is not None:
            poses.append(truth)
    if not poses:
        if split is not None and found:
            names = ", ".join(str(b) for b in found)
            raise MvposeError(f"no ground truth of {names} is in the {split} split "
                              f"({describe_split(dataset or 'h36m', split)}; "
                              f"{describe_split('totalcapture', split)})")
        raise MvposeError("give at least one --motion file or bag")
    return np.concatenate(poses)


def learn_priors(motions: Sequence[str], bags: Sequence[str], out: str, min_std: float = 0.0,
                 split: str | None = None, dataset: str | None = None) -> int:
    """Learn the priors from every pose of ``motions`` and ``bags`` (in ``split``), save to ``out``; the count."""
    from mvpose_ros.core.pose3d.limb_priors import LimbPriors

    poses = collect_poses(motions, bags, split, dataset)
    source = ", ".join([*motions, *bags]) + (f" ({split} split)" if split else "")
    priors = LimbPriors.from_poses(poses, source=source).with_min_std(min_std)
    priors.save(out)
    return len(poses)
