"""Human3.6M in the layout of the official cross-view fusion code, to a bag (layout: ``bag_schema``).

Expected layout (what the original multiview-pose code prepares)::

    ROOT/images/<image>                 e.g. s_09_act_02_subact_01_ca_01/s_09_act_02_subact_01_ca_01_000001.jpg
    ANNOTATION.pkl                      e.g. ROOT/annot/h36m_validation.pkl

The annotation is a pickled list of records, one per image and camera, each a
dict with ``image`` (path under ROOT/images), ``subject``, ``action``,
``subaction`` (ints), ``image_id`` (frame number), ``camera_id`` (0..3),
``joints_2d`` (17, 2) px, ``joints_vis`` (17, 1..3), 3D joints in the camera
frame in mm (``joints_3d_camera``, or ``joints_3d`` in the older files, which
hold camera-frame joints too) and ``camera``: {``R`` (3, 3) world -> camera,
``T`` (3, 1) camera centre in world mm, ``fx``, ``fy``, ``cx``, ``cy``, ``k``
(3, 1), ``p`` (2, 1), optional ``name``}. Joint order is H36M17.

The pickle is untrusted input: it is read with a restricted unpickler that
builds only numpy arrays, numpy scalars and dtypes, and builtin containers;
anything else raises MvposeError.

One bag holds one subject (the rig is per subject: H36M recalibrated each
session). Sequences (action, subaction) follow each other in numeric order;
within one, stamps are ``image_id / 50`` s from the sequence start, and each
sequence starts 1 s after the previous one ends. Ground truth 3D is camera 0's
camera-frame joints taken to world metres (Z up, as the dataset's world).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from mvpose_ros.core.calibration._fields import camera_or_error
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.core.safe_load import relative_path, restricted_unpickle
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.bag_writer import BagWriter
from mvpose_ros.io.image_codec import DEFAULT_JPEG_QUALITY

__all__ = ["H36M_ACTIONS", "action_numbers", "load_annotations", "h36m_rig", "group_frames", "convert_h36m"]

#: Action index -> name, as the official code numbers them (2..16).
H36M_ACTIONS = {
    2: "Directions", 3: "Discussion", 4: "Eating", 5: "Greeting", 6: "Phoning", 7: "Photo", 8: "Posing",
    9: "Purchases", 10: "Sitting", 11: "SittingDown", 12: "Smoking", 13: "Waiting", 14: "WalkDog",
    15: "Walking", 16: "WalkTogether",
}
H36M_FPS = 50.0
_SEQUENCE_GAP_NS = 1_000_000_000

def action_numbers(actions: list[str | int] | None) -> list[int] | None:
    """The official code's action numbers (2..16) of numbers or names in any spelling ('WalkDog', 'Walking').

    Raises MvposeError naming an action that is neither.
    """
    from mvpose_ros.core.evaluation.methods import h36m_column

    if not actions:
        return None
    by_column = {h36m_column(name): number for number, name in H36M_ACTIONS.items()}
    numbers = []
    for action in actions:
        text = str(action).strip()
        number = int(text) if text.isdigit() else by_column.get(h36m_column(text))
        if number is None:
            raise MvposeError(f"option --actions: '{text}' is not a Human3.6M action (names "
                              f"{', '.join(H36M_ACTIONS.values())} or numbers 2..16)")
        numbers.append(number)
    return numbers


def load_annotations(path: str | Path) -> list[dict]:
    """The records of an annotation pickle (see module docstring), read without running code."""
    path = Path(path)
    if not path.is_file():
        raise MvposeError(f"annotation file '{path}' does not exist")
    data = restricted_unpickle(path.read_bytes(), f"annotation file '{path}'")
    if isinstance(data, dict) and "db" in data:  # the official code's quickload cache
        data = data["db"]
    if not isinstance(data, list) or not all(isinstance(r, dict) for r in data):
        raise MvposeError(f"annotation file '{path}' must hold a list of records (dicts)")
    return data


def _field(record: dict, key: str, where: str):
    if key not in record:
        raise MvposeError(f"{where}: missing field '{key}'")
    return record[key]


def _int_field(record: dict, key: str, where: str) -> int:
    value = _field(record, key, where)
    try:
        return int(value)
    except (TypeError, ValueError, OverflowError) as exc:
        raise MvposeError(f"{where}: field '{key}' must be an integer, got {value!r}") from exc


def _points(value: object, columns: int, where: str, key: str) -> np.ndarray:
    """``value`` as (17, >= columns) float64; MvposeError naming the field otherwise."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise MvposeError(f"{where}: field '{key}' is not a numeric array ({exc})") from exc
    if array.ndim == 1 and columns == 1 and array.shape[0] == 17:
        array = array[:, None]
    if array.ndim != 2 or array.shape[0] != 17 or array.shape[1] < columns:
        raise MvposeError(f"{where}: field '{key}' must be (17, {columns}), got {array.shape}")
    return array


def h36m_rig(records: list[dict], image_sizes: dict[int, tuple[int, int]], source: str) -> CameraRig:
    """The rig of one subject from its records' ``camera`` fields (mm -> m), cameras in camera_id order."""
    by_camera: dict[int, dict] = {}
    for record in records:
        by_camera.setdefault(_int_field(record, "camera_id", source), record)
    cameras = []
    for camera_id in sorted(by_camera):
        where = f"{source}: camera_id {camera_id}"
        cam = _field(by_camera[camera_id], "camera", where)
        try:
            R = np.asarray(cam["R"], dtype=np.float64).reshape(3, 3)
            centre = np.asarray(cam["T"], dtype=np.float64).reshape(3) / 1000.0
            K = [[float(cam["fx"]), 0.0, float(cam["cx"])], [0.0, float(cam["fy"]), float(cam["cy"])], [0, 0, 1]]
            k = np.asarray(cam["k"], dtype=np.float64).reshape(3)
            p = np.asarray(cam["p"], dtype=np.float64).reshape(2)
        except (KeyError, ValueError, TypeError, IndexError, AttributeError, OverflowError) as exc:
            raise MvposeError(f"{where}: field 'camera' lacks R, T, fx, fy, cx, cy, k or p ({exc})") from exc
        name = str(cam.get("name", camera_id)) if isinstance(cam, dict) else str(camera_id)
        width, height = image_sizes[camera_id]
        cameras.append(camera_or_error(where, K=K, R=R, t=-R @ centre, width=width, height=height,
                                       dist=np.concatenate([k, p]), dist_model="h36m", name=name))
    return CameraRig(tuple(cameras))


def group_frames(records: list[dict], source: str) -> dict[tuple[int, int], dict[int, dict[int, dict]]]:
    """{(action, subaction): {image_id: {camera_id: record}}} in numeric order."""
    sequences: dict[tuple[int, int], dict[int, dict[int, dict]]] = defaultdict(lambda: defaultdict(dict))
    for index, record in enumerate(records):
        where = f"{source}: record {index}"
        key = (_int_field(record, "action", where), _int_field(record, "subaction", where))
        image_id = _int_field(record, "image_id", where)
        sequences[key][image_id][_int_field(record, "camera_id", where)] = record
    return {key: dict(sorted(frames.items())) for key, frames in sorted(sequences.items())}


def _camera_joints(record: dict, where: str) -> np.ndarray:
    joints = record.get("joints_3d_camera", record.get("joints_3d"))
    if joints is None:
        raise MvposeError(f"{where}: missing field 'joints_3d_camera' (or 'joints_3d')")
    joints = _points(joints, 3, where, "joints_3d_camera")
    if joints.shape != (17, 3):
        raise MvposeError(f"{where}: 3D joints must be (17, 3), got {joints.shape}")
    return joints


def _read_image(root: Path, record: dict, where: str) -> np.ndarray:
    path = relative_path(root / "images", str(_field(record, "image", where)), f"{where}: field 'image'")
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise MvposeError(f"{where}: image '{path}' is missing or not an image")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def _frames(root: Path, sequences: dict, n_views: int, rig: CameraRig, subject: int,
            source: str) -> Iterator[tuple[int, list[np.ndarray], np.ndarray, np.ndarray, np.ndarray, dict]]:
    start = 0
    for (action, subaction), frames in sequences.items():
        first = next(iter(frames))
        meta = {"subject": f"S{subject}", "action": H36M_ACTIONS.get(action, str(action)), "action_id": action,
                "subaction": subaction, "fps": H36M_FPS, "source": f"Human3.6M ({Path(source).name})"}
        stamp = start
        for image_id, views in frames.items():
            where = f"{source}: S{subject} action {action} subaction {subaction} image_id {image_id}"
            if len(views) != n_views:
                continue  # the official code also drops frames some camera lacks
            records = [views[c] for c in sorted(views)]
            stamp = start + round((image_id - first) / H36M_FPS * 1e9)
            images = [_read_image(root, r, where) for r in records]
            cam0 = rig[0]
            joints_world = cam0.camera_to_world(_camera_joints(records[0], where) / 1000.0)
            uv = np.stack([_points(_field(r, "joints_2d", where), 2, where, "joints_2d")[:, :2] for r in records])
            vis = np.stack([_points(r.get("joints_vis", np.ones((17, 1))), 1, where, "joints_vis")[:, 0]
                            for r in records])
            yield stamp, images, joints_world, uv, (vis > 0).astype(np.float64), meta
        start = stamp + _SEQUENCE_GAP_NS


def convert_h36m(
    root: str | Path,
    annotation: str | Path,
    out: str | Path,
    subject: int | None = None,
    actions: list[int] | None = None,
    max_frames: int | None = None,
    storage: str = "sqlite3",
    compression: str = "none",
    image_format: str = "jpeg",
    jpeg_quality: int = DEFAULT_JPEG_QUALITY,
    progress: bool = False,
) -> int:
    """Write one subject's synchronized frames into a bag at ``out``; returns the frame count.

    Raises MvposeError naming the annotation, record or image that is wrong.
    """
    root, source = Path(root), str(annotation)
    records = load_annotations(annotation)
    where = f"annotation file '{source}'"
    subjects = sorted({_int_field(r, "subject", f"{where} record {i}") for i, r in enumerate(records)})
    if subject is None:
        if len(subjects) != 1:
            raise MvposeError(f"{where} holds subjects {subjects}; choose one with parameter 'subject'")
        subject = subjects[0]
    records = [r for r in records if int(r["subject"]) == int(subject)]
    if actions:
        records = [r for i, r in enumerate(records) if _int_field(r, "action", f"{where} record {i}") in set(actions)]
    if not records:
        raise MvposeError(f"{where} has no records for subject {subject} (has {subjects})")
    sequences = group_frames(records, source)
    first_records = {}
    for frames in sequences.values():
        for views in frames.values():
            for camera_id, record in views.items():
                first_records.setdefault(camera_id, record)
    sizes = {}
    for camera_id, record in first_records.items():
        image = _read_image(root, record, f"{where} camera_id {camera_id}")
        sizes[camera_id] = (image.shape[1], image.shape[0])
    rig = h36m_rig(records, sizes, source)
    total = sum(len(f) for f in sequences.values())
    with BagWriter(out, rig, storage=storage, compression=compression, with_3d=True, with_2d=True,
                   image_format=image_format, jpeg_quality=jpeg_quality, progress=progress,
                   total_frames=min(total, max_frames or total)) as writer:
        for stamp, images, joints, uv, vis, meta in _frames(root, sequences, len(rig), rig, int(subject), source):
            if max_frames is not None and writer.frames_written >= max_frames:
                break
            writer.write_frame(stamp, images, joints, uv, vis, metadata=meta)
        return writer.frames_written
