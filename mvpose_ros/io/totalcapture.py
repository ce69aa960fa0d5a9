"""Total Capture: synchronized camera videos + ``calibration.cal`` + ``gt_skel_gbl_pos.txt`` to a bag.

Inputs per sequence (e.g. ``s1/acting1``): one video per camera
(``TC_S1_acting1_cam1.mp4`` ...), the dataset's ``calibration.cal`` (read by
``load_rig``, Total Capture format) and ``gt_skel_gbl_pos.txt``: a header line of
joint names, then one line per frame of 3 numbers per joint in that order,
world positions in inches (Total Capture's world is Y up).

Ground truth is converted at load: inches -> metres, the 21 Total Capture
joints -> H36M17 (``joint_maps.TOTALCAPTURE21_TO_H36M17``; ``head`` has no
source and stays NaN), and, with ``z_up`` (default), both rig and joints are
re-expressed in a Z-up world (``TOTALCAPTURE_Z_UP_FROM_Y_UP``). Ground-truth row
``k + gt_offset`` belongs to bag frame ``k``.

Subject and sequence ('S1', 'acting3') are read from the metadata given, else from the video and bag
names (``TC_S1_acting3_cam1.mp4``, ``s1_acting3``), and written to the bag's metadata with the sequence's
standard split (``core.evaluation.splits``: 'train', 'test' or none); ``split`` refuses a sequence of
another split.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mvpose_ros.core.calibration import load_rig
from mvpose_ros.core.calibration.totalcapture import TOTALCAPTURE_Z_UP_FROM_Y_UP
from mvpose_ros.core.joint_maps import TOTALCAPTURE21_TO_H36M17
from mvpose_ros.core.skeleton import TOTALCAPTURE21
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.image_codec import DEFAULT_JPEG_QUALITY
from mvpose_ros.io.video import convert_videos

__all__ = ["INCH", "load_gt_positions", "gt_to_h36m", "sequence_metadata", "convert_totalcapture"]

INCH = 0.0254  # metres


def load_gt_positions(path: str | Path) -> np.ndarray:
    """``gt_skel_gbl_pos.txt`` as (F, 21, 3) metres in TOTALCAPTURE21 order (Total Capture's Y-up world).

    Raises MvposeError naming the file for a missing file, unknown or missing joint names, or rows that do not
    hold 3 numbers per joint.
    """
    path = Path(path)
    if not path.is_file():
        raise MvposeError(f"Total Capture ground-truth file '{path}' does not exist")
    try:
        with path.open(encoding="utf-8") as f:
            names = f.readline().split()
            values = np.loadtxt(f, dtype=np.float64, ndmin=2)
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise MvposeError(f"Total Capture ground-truth file '{path}' is malformed ({exc})") from exc
    missing = [n for n in TOTALCAPTURE21.joint_names if n not in names]
    if missing:
        raise MvposeError(f"Total Capture ground-truth file '{path}': header lacks joint(s) {', '.join(missing)}")
    if values.size == 0 or values.shape[1] != 3 * len(names):
        raise MvposeError(f"Total Capture ground-truth file '{path}': rows must hold 3 numbers for each of the "
                          f"{len(names)} header joints, got {values.shape[1] if values.size else 0}")
    positions = values.reshape(len(values), len(names), 3)
    order = [names.index(n) for n in TOTALCAPTURE21.joint_names]
    return positions[:, order] * INCH


def gt_to_h36m(positions: np.ndarray, z_up: bool = True) -> np.ndarray:
    """(F, 21, 3) Total Capture joints (metres, Y up) -> (F, 17, 3) H36M17 joints, Z up when ``z_up``."""
    joints = TOTALCAPTURE21_TO_H36M17.apply(positions)
    return joints @ TOTALCAPTURE_Z_UP_FROM_Y_UP.T if z_up else joints


def sequence_metadata(videos: Sequence[str | Path], out: str | Path, metadata: dict | None = None,
                      split: str | None = None) -> dict:
    """Subject, action and split of a sequence (see the module docstring); MvposeError when ``split`` differs."""
    from mvpose_ros.core.evaluation.splits import SPLITS, describe_split, split_of, totalcapture_sequence

    given = metadata or {}
    subject, sequence = totalcapture_sequence(given.get("subject", ""), given.get("action", ""))
    names = [Path(v).stem for v in videos] + [Path(out).name]
    found_subject, found_sequence = totalcapture_sequence(*names)
    subject, sequence = subject or found_subject, sequence or found_sequence
    info = {k: v for k, v in (("subject", subject), ("action", sequence)) if v}
    info["split"] = split_of("totalcapture", subject or "", sequence or "")
    if split is not None:
        if split not in SPLITS:
            raise MvposeError(f"option --split must be one of {list(SPLITS)}, got '{split}'")
        if info["split"] != split:
            raise MvposeError(f"option --split {split}: sequence {subject or '(subject unknown)'} "
                              f"{sequence or '(sequence unknown)'} (from the metadata, or the names "
                              f"{', '.join(names)}) is not in {describe_split('totalcapture', split)}")
    return info


def convert_totalcapture(
    calibration: str | Path,
    videos: Sequence[str | Path],
    gt_file: str | Path | None,
    out: str | Path,
    cameras: Sequence[str] | None = None,
    z_up: bool = True,
    gt_offset: int = 0,
    offsets: Sequence[int] | None = None,
    max_frames: int | None = None,
    storage: str = "sqlite3",
    compression: str = "none",
    image_format: str = "jpeg",
    jpeg_quality: int = DEFAULT_JPEG_QUALITY,
    progress: bool = False,
    metadata: dict | None = None,
    split: str | None = None,
) -> int:
    """Write a Total Capture sequence into a bag; returns the frame count.

    ``cameras`` names the rig cameras the videos show, in order (default: the
    first ``len(videos)`` cameras, ``cam1`` ...). ``split``: 'train' | 'test', refuse a sequence outside it.
    """
    labels = sequence_metadata(videos, out, metadata, split)
    rig = load_rig(calibration, format="totalcapture", z_up=z_up)
    names = list(cameras) if cameras else rig.names[: len(videos)]
    rig = rig.subset(names)
    joints = None
    if gt_file is not None:
        if gt_offset < 0:
            raise MvposeError(f"parameter 'gt_offset' must be >= 0, got {gt_offset}")
        joints = gt_to_h36m(load_gt_positions(gt_file), z_up=z_up)[gt_offset:]
    info = {"source": f"Total Capture ({Path(calibration).parent.name})", "gt_offset": gt_offset}
    info.update(labels)
    info.update({k: v for k, v in (metadata or {}).items() if v not in ("", None)})
    count, _ = convert_videos(rig, videos, out, offsets=offsets, max_frames=max_frames, storage=storage,
                              compression=compression, image_format=image_format, jpeg_quality=jpeg_quality,
                              progress=progress, metadata=info, joints_3d=joints)
    return count
