"""The standard train/test splits of Human3.6M and Total Capture, by subject and sequence.

Human3.6M (the protocol of the paper and most work since): train S1, S5, S6, S7, S8; test S9, S11.
Total Capture (Trumble et al. 2017, as the paper's Table 5 uses it): train subjects 1-3 on ROM1-3,
Walking1 and 3, Freestyle1-2 and Acting1-2; test subjects 1-5 on Walking2, Freestyle3 and Acting3
(subjects 4 and 5 are never seen in training). Any other sequence is in neither split.

Labels come from a frame's ``/dataset/metadata`` (``subject``, ``action``, ``source``) or from names
such as ``s1_acting3`` / ``TC_S1_acting3_cam1``.
"""

from __future__ import annotations

import re
from collections.abc import Mapping

from mvpose_ros.errors import MvposeError

__all__ = ["SPLITS", "SPLIT_DATASETS", "H36M_SPLIT", "TOTALCAPTURE_SPLIT", "totalcapture_sequence", "split_of",
           "dataset_of", "describe_split"]

SPLITS = ("train", "test")
SPLIT_DATASETS = ("h36m", "totalcapture")
H36M_SPLIT = {"train": ("S1", "S5", "S6", "S7", "S8"), "test": ("S9", "S11")}
#: split -> (subjects, sequences)
TOTALCAPTURE_SPLIT = {
    "train": (("S1", "S2", "S3"),
              ("rom1", "rom2", "rom3", "walking1", "walking3", "freestyle1", "freestyle2", "acting1", "acting2")),
    "test": (("S1", "S2", "S3", "S4", "S5"), ("walking2", "freestyle3", "acting3")),
}
_TC_SEQUENCE = re.compile(r"(?:^|[^a-z])(rom|walking|freestyle|acting)[ _]?([0-9])(?![0-9])")
_TC_SUBJECT = re.compile(r"(?:^|[^a-z0-9])(?:s|subject)[ _]?([1-5])(?![0-9])")
_H36M_SUBJECT = re.compile(r"(?:^|[^a-z0-9])s[ _]?0?([0-9]{1,2})(?![0-9])")


def totalcapture_sequence(*texts: object) -> tuple[str | None, str | None]:
    """('S1'..'S5' or None, 'acting3' / 'rom1' / ... or None) found in the texts (metadata or file names)."""
    text = " ".join(str(t) for t in texts).lower()
    subject, sequence = _TC_SUBJECT.search(text), _TC_SEQUENCE.search(text)
    return (f"S{subject.group(1)}" if subject else None,
            f"{sequence.group(1)}{sequence.group(2)}" if sequence else None)


def _h36m_subject(subject: object) -> str | None:
    found = _H36M_SUBJECT.search(" " + str(subject).lower())
    return f"S{int(found.group(1))}" if found else None


def split_of(dataset: str, subject: object, action: object = "") -> str | None:
    """'train', 'test' or None (in neither) for a frame of ``dataset`` ('h36m' | 'totalcapture')."""
    if dataset == "h36m":
        name = _h36m_subject(subject)
        return next((s for s, members in H36M_SPLIT.items() if name in members), None)
    if dataset == "totalcapture":
        subj, sequence = totalcapture_sequence(subject, action)
        return next((s for s, (subjects, sequences) in TOTALCAPTURE_SPLIT.items()
                     if subj in subjects and sequence in sequences), None)
    raise MvposeError(f"a train/test split is defined for datasets {list(SPLIT_DATASETS)}, got '{dataset}'")


def dataset_of(metadata: Mapping) -> str | None:
    """'h36m' or 'totalcapture' from a frame's metadata ``source``, else None.

    The dataset converters start it with the dataset's name ('Human3.6M (...)', 'Human3.6M release (...)',
    'Total Capture (...)'); a synthetic render of a dataset's motion ('synthetic render of Human3.6M ...')
    is no frame of the dataset.
    """
    source = str(metadata.get("source", "")).strip().lower()
    if source.startswith(("human3.6m", "h36m")):
        return "h36m"
    if source.startswith(("total capture", "totalcapture")):
        return "totalcapture"
    return None


def describe_split(dataset: str, split: str) -> str:
    """The split in words, for messages."""
    if dataset == "h36m":
        return f"Human3.6M {split}: subjects {', '.join(H36M_SPLIT[split])}"
    subjects, sequences = TOTALCAPTURE_SPLIT[split]
    return f"Total Capture {split}: subjects {', '.join(subjects)} x {', '.join(sequences)}"
