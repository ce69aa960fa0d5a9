"""Human3.6M as released (per-subject videos and ``D3_Positions`` CDF poses) to bags, one bag per subject.

Release layout (what the dataset's download gives, one folder per subject)::

    ROOT/S9/Videos/<Action>.<camera>.mp4                 e.g. 'Walking 1.54138969.mp4'
    ROOT/S9/MyPoseFeatures/D3_Positions/<Action>.cdf     e.g. 'Walking 1.cdf'

A CDF's variable ``Pose`` holds (1, F, 96): per frame 32 joints x (x, y, z) in the mocap world,
millimetres, Z up, at the videos' 50 Hz. It is read with cdflib (the ``h36m`` extra), taken to H36M17
by ``H36M32_TO_H36M17`` and to metres at load. Cameras are the shipped rig of the subject
(``mvpose_ros/data/rigs/h36m_<S>.yaml``, converted from ``h36m_cameras.json``) unless a calibration
file is given (the dataset's camera json: that subject's extrinsics; or any rig ``load_rig`` reads).

Video frame k shows pose row k; a sequence ends at its shortest video or its last pose row. ``stride``
keeps every K-th frame. Within a sequence stamps are ``k / 50`` s (k the video frame) from its start;
sequences follow each other in name order, 1 s apart, as in ``io.h36m``. Each frame also carries the
ground truth projected into every view (``keypoints_2d_gt``, visibility = inside the image).

A CDF that is missing, corrupt or lacks ``Pose``, or a missing or unreadable video, raises MvposeError
naming the file (and the variable). cdflib parses each CDF in a child process stopped after
``CDF_READ_TIMEOUT_S``: on some damaged files it would otherwise loop for a very long time.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from mvpose_ros.core.calibration import detect_format, load_rig, load_shipped_rig
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.bag_writer import BagWriter
from mvpose_ros.io.image_codec import DEFAULT_JPEG_QUALITY
from mvpose_ros.io.render import joint_visibility
from mvpose_ros.io.video import fit_rig_to_videos, open_videos

__all__ = ["H36M32_TO_H36M17", "POSE_VARIABLE", "RELEASE_FPS", "CDF_READ_TIMEOUT_S", "RawSequence", "is_release_layout",
           "release_subjects", "read_d3_positions", "release_rig", "find_sequences", "convert_h36m_release"]

#: The 17 of H36M's 32 mocap joints the 17-joint skeleton keeps, in H36M17 order (pelvis, right leg,
#: left leg, spine, thorax, neck/nose, head, left arm, right arm): the selection of the official
#: cross-view fusion code and of VideoPose3D.
H36M32_TO_H36M17 = (0, 1, 2, 3, 6, 7, 8, 12, 13, 14, 15, 17, 18, 19, 25, 26, 27)
POSE_VARIABLE = "Pose"
RELEASE_FPS = 50.0
_SEQUENCE_GAP_NS = 1_000_000_000
_NS = 1_000_000_000


@dataclass(frozen=True)
class RawSequence:
    """One take: subject ('S9'), name ('Walking 1'), its CDF and its videos in rig camera order."""

    subject: str
    name: str
    poses: Path
    videos: tuple[Path, ...]

    @property
    def action(self) -> str:
        """The action without its take number ('Walking 1' -> 'Walking')."""
        return re.sub(r"[\s_]*\d+$", "", self.name) or self.name

    @property
    def subaction(self) -> str:
        """The take number ('Walking 1' -> '1'), '' for the first take."""
        found = re.search(r"(\d+)$", self.name)
        return found.group(1) if found and self.action != self.name else ""


def _poses_dir(root: Path, subject: str) -> Path:
    return root / subject / "MyPoseFeatures" / "D3_Positions"


def is_release_layout(root: str | Path) -> bool:
    """Whether ``root`` holds subjects in the release layout (``S*/MyPoseFeatures/D3_Positions``)."""
    return bool(release_subjects(root))


def release_subjects(root: str | Path) -> list[str]:
    """Subjects ('S1', 'S9', ...) of a release folder, in numeric order."""
    root = Path(root)
    if not root.is_dir():
        return []
    found = [p.name for p in root.iterdir() if re.fullmatch(r"S\d+", p.name) and _poses_dir(root, p.name).is_dir()]
    return sorted(found, key=lambda s: int(s[1:]))


#: The CDF is parsed in a child process that is stopped after this long: cdflib walks a damaged file's
#: record counts as they stand: one dimension count damaged to 2**31 means billions of Python steps and a
#: list of that many ints.
CDF_READ_TIMEOUT_S = 60.0
_CDF_CHILD = r"""
import sys
import numpy as np
import cdflib

path, out, name = sys.argv[1:4]
def fail(kind, text):
    sys.stderr.write("\nMVPOSE_CDF:" + kind + ":" + text.replace("\n", " "))
    sys.exit(3)
try:
    cdf = cdflib.CDF(path)
    info = cdf.cdf_info()
    names = list(info.zVariables) + list(info.rVariables)
except Exception as exc:
    fail("corrupt", f"{type(exc).__name__}: {exc}")
if name not in names:
    fail("missing", ", ".join(names) or "none")
try:
    data = np.asarray(cdf.varget(name), dtype=np.float64)
except Exception as exc:
    fail("unreadable", f"{type(exc).__name__}: {exc}")
np.save(out, data, allow_pickle=False)
"""


def _read_cdf_variable(path: Path, variable: str, timeout_s: float) -> np.ndarray:
    """One variable of a CDF as float64, parsed by cdflib in a child process bounded by ``timeout_s``."""
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory(prefix="mvpose_cdf_") as tmp:
        out = Path(tmp) / "data.npy"
        try:
            proc = subprocess.run([sys.executable, "-c", _CDF_CHILD, str(path), str(out), variable],
                                  capture_output=True, text=True, timeout=timeout_s)
        except subprocess.TimeoutExpired as exc:
            raise MvposeError(f"Human3.6M pose file '{path}' is corrupt: reading variable '{variable}' took longer "
                              f"than {timeout_s:g} s") from exc
        marker = proc.stderr.rfind("MVPOSE_CDF:")
        if proc.returncode != 0 or not out.is_file():
            kind, _, text = proc.stderr[marker + 11:].partition(":") if marker >= 0 else ("died", "", "")
            if kind == "corrupt":
                raise MvposeError(f"Human3.6M pose file '{path}' is corrupt or not a CDF ({text})")
            if kind == "missing":
                raise MvposeError(f"Human3.6M pose file '{path}' has no variable '{variable}' (variables: {text})")
            if kind == "unreadable":
                raise MvposeError(f"Human3.6M pose file '{path}': variable '{variable}' cannot be read ({text})")
            raise MvposeError(f"Human3.6M pose file '{path}': the CDF reader failed (exit {proc.returncode}: "
                              f"{proc.stderr.strip()[-200:]})")
        return np.load(out, allow_pickle=False)


def read_d3_positions(path: str | Path, timeout_s: float = CDF_READ_TIMEOUT_S) -> np.ndarray:
    """A ``D3_Positions`` CDF as (F, 17, 3) world metres (H36M17 order).

    Raises MvposeError naming the file for a missing, corrupt or truncated CDF (or one whose parse takes
    longer than ``timeout_s``), and the file and variable for a missing ``Pose``, one that does not hold
    32 x 3 values per frame, or non-finite values.
    """
    import importlib.util

    path = Path(path)
    if importlib.util.find_spec("cdflib") is None:
        raise MvposeError(f"reading '{path}' needs cdflib (the Human3.6M CDF reader): pip install .[h36m]")
    if not path.is_file():
        raise MvposeError(f"Human3.6M pose file '{path}' does not exist")
    data = _read_cdf_variable(path, POSE_VARIABLE, timeout_s)
    if data.ndim < 1 or data.shape[-1] != 96 or data.size == 0:
        raise MvposeError(f"Human3.6M pose file '{path}': variable '{POSE_VARIABLE}' must hold 96 values "
                          f"(32 joints x 3) per frame, got shape {data.shape}")
    joints = data.reshape(-1, 32, 3)
    if not np.isfinite(joints).all():
        raise MvposeError(f"Human3.6M pose file '{path}': variable '{POSE_VARIABLE}' holds non-finite values")
    return joints[:, list(H36M32_TO_H36M17)] / 1000.0


def release_rig(subject: str, calibration: str | Path | None = None) -> CameraRig:
    """The subject's cameras: the shipped rig, or ``calibration`` (the H36M json: that subject's extrinsics)."""
    if calibration is None:
        return load_shipped_rig(f"h36m_{subject}")
    if detect_format(calibration) == "h36m":
        return load_rig(calibration, subject=subject)
    return load_rig(calibration)


def _action_key(text: str) -> str:
    from mvpose_ros.core.evaluation.methods import h36m_column

    return h36m_column(text) or re.sub(r"[^a-z]", "", text.lower())


def _wanted(sequence: RawSequence, actions: Sequence[str] | None) -> bool:
    """Whether the take matches one of ``actions``: its name ('Walking 1'), or its action in any spelling."""
    if not actions:
        return True
    from mvpose_ros.io.h36m import H36M_ACTIONS

    for wanted in actions:
        text = str(wanted).strip()
        if text.isdigit():
            text = H36M_ACTIONS.get(int(text), text)
        if text.lower() == sequence.name.lower() or _action_key(text) == _action_key(sequence.action):
            return True
    return False


def find_sequences(root: str | Path, subject: str, rig: CameraRig,
                   actions: Sequence[str] | None = None) -> list[RawSequence]:
    """The subject's takes (name order) that match ``actions``, each with one video per rig camera.

    Raises MvposeError naming the folder for a subject with no poses, or the video a take lacks.
    """
    root = Path(root)
    folder = _poses_dir(root, subject)
    if not folder.is_dir():
        raise MvposeError(f"Human3.6M release '{root}': subject {subject} has no folder '{folder}'")
    sequences = []
    for cdf in sorted(folder.glob("*.cdf")):
        videos = tuple(root / subject / "Videos" / f"{cdf.stem}.{camera.name}.mp4" for camera in rig)
        sequence = RawSequence(subject, cdf.stem, cdf, videos)
        if not _wanted(sequence, actions):
            continue
        missing = [str(v) for v in videos if not v.is_file()]
        if missing:
            raise MvposeError(f"Human3.6M release: take '{cdf.stem}' of {subject} lacks video(s) {', '.join(missing)} "
                              f"(leave the take out with --actions)")
        sequences.append(sequence)
    if not sequences:
        raise MvposeError(f"Human3.6M release '{root}': no take of {subject} matches actions {list(actions or [])}")
    return sequences


def _sequence_frames(sequence: RawSequence, stride: int) -> Iterator[tuple[int, list[np.ndarray], np.ndarray]]:
    """(video frame index, V RGB images, (17, 3) metres) every ``stride`` frames until a video or the poses end."""
    joints = read_d3_positions(sequence.poses)
    captures = open_videos(sequence.videos)
    try:
        for k in range(0, len(joints), stride):
            images = []
            for capture in captures:
                ok, frame = capture.read()
                if not ok:
                    return
                images.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
                for _ in range(stride - 1):
                    capture.grab()
            yield k, images, joints[k]
    finally:
        for capture in captures:
            capture.release()


def _video_sizes(videos: Sequence[Path]) -> list[tuple[int, int]]:
    sizes = []
    for capture, video in zip(open_videos(videos), videos):
        width, height = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)), int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
        capture.release()
        if width <= 0 or height <= 0:
            raise MvposeError(f"video '{video}' reports no frame size")
        sizes.append((width, height))
    return sizes


def _write_subject(root: Path, subject: str, out: Path, actions, stride: int, max_frames: int | None,
                   calibration, writer_options: dict) -> int:
    rig = release_rig(subject, calibration)
    sequences = find_sequences(root, subject, rig, actions)
    rig = fit_rig_to_videos(rig, _video_sizes(sequences[0].videos), sequences[0].videos)
    with BagWriter(out, rig, with_3d=True, with_2d=True, **writer_options) as writer:
        start = 0
        for sequence in sequences:
            meta = {"subject": subject, "action": sequence.action, "subaction": sequence.subaction,
                    "take": sequence.name, "fps": RELEASE_FPS / stride, "stride": stride,
                    "source": f"Human3.6M release ({sequence.poses.name})"}
            stamp = start
            for k, images, joints in _sequence_frames(sequence, stride):
                if max_frames is not None and writer.frames_written >= max_frames:
                    return writer.frames_written
                for image, camera, video in zip(images, rig, sequence.videos):
                    if image.shape[:2] != (camera.height, camera.width):
                        raise MvposeError(f"video '{video}' is {image.shape[1]}x{image.shape[0]} but camera "
                                          f"'{camera.name}' is {camera.width}x{camera.height}")
                uv, visible = joint_visibility(rig, joints)
                stamp = start + round(k / RELEASE_FPS * _NS)
                writer.write_frame(stamp, images, joints, uv, visible.astype(np.float64), metadata=meta)
            start = stamp + _SEQUENCE_GAP_NS
        return writer.frames_written


def convert_h36m_release(
    root: str | Path,
    out: str | Path,
    subjects: Sequence[str] | None = None,
    actions: Sequence[str] | None = None,
    stride: int = 1,
    max_frames: int | None = None,
    calibration: str | Path | None = None,
    storage: str = "sqlite3",
    compression: str = "none",
    image_format: str = "jpeg",
    jpeg_quality: int = DEFAULT_JPEG_QUALITY,
    progress: bool = False,
) -> dict[str, int]:
    """Write one bag per subject, ``out/<S>``; returns {subject: frames written}.

    subjects : e.g. ['S9', 'S11'] (default: every subject under ``root``); actions : take names or action
    names in any spelling ('Walking', 'Walking 1', 'WalkDog', or the official code's numbers 2..16);
    max_frames : per subject. Raises MvposeError naming the folder, file, variable or option that is wrong.
    """
    root, out = Path(root), Path(out)
    if int(stride) < 1:
        raise MvposeError(f"option --stride must be >= 1, got {stride}")
    available = release_subjects(root)
    if not available:
        raise MvposeError(f"'{root}' is not a Human3.6M release folder (no S*/MyPoseFeatures/D3_Positions)")
    chosen = [s if str(s).upper().startswith("S") else f"S{s}" for s in (subjects or available)]
    unknown = [s for s in chosen if s not in available]
    if unknown:
        raise MvposeError(f"option --subjects: {', '.join(unknown)} not in '{root}' (has {', '.join(available)})")
    taken = [out / s for s in chosen if (out / s).exists()]
    if taken:
        raise MvposeError(f"option --out: '{taken[0]}' exists already; choose a new output folder")
    out.mkdir(parents=True, exist_ok=True)
    options = {"storage": storage, "compression": compression, "image_format": image_format,
               "jpeg_quality": jpeg_quality, "progress": progress}
    return {s: _write_subject(root, s, out / s, actions, int(stride), max_frames, calibration, options)
            for s in chosen}
