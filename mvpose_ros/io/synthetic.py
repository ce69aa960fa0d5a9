"""Synthetic multi-camera scenes: real motion capture seen and rendered by a calibrated rig.

A motion clip (``.npz`` with ``joints_3d_mm`` (F, 17, 3) world millimetres,
Z up, H36M joint order, optional ``fps`` and ``source``) is converted to metres
and drawn in every camera of a rig (``render.render_view``), with optional box
occluders placed between the person and the cameras. Every frame comes with
full ground truth: 3D joints, their 2D projections and per-view visibility.

Several motion clips make a scene of several people (``place_people``): the first clip stays where
it is (so its person is exactly the one-person scene of that clip), each next one is resampled to the
first one's rate and length and moved to the free floor spot nearest the first one's mean position
where it stays ``gap_m`` from everyone at every frame and in view of every camera. Bodies are drawn
into the same images (far to near); visibility counts occluder boxes only, not other people.

The built-in clip (``load_motion('builtin')``) is 500 frames (10 s at 50 fps)
of Human3.6M subject S11 "walking 1", recovered from the public Human3.6M
exponential-map release (Human3.6M terms apply: research use; see
``mvpose_ros/data/motion/README.md``).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mvpose_ros.core.calibration import load_rig, load_shipped_rig
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.core.people.simulated_detections import resample_motion
from mvpose_ros.core.safe_load import load_npz
from mvpose_ros.core.skeleton import H36M17, Skeleton
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.bag_writer import BagWriter
from mvpose_ros.io.image_codec import DEFAULT_JPEG_QUALITY
from mvpose_ros.io.render import BodyStyle, Occluder, joint_visibility, render_view

__all__ = [
    "BUILTIN_MOTION",
    "Motion",
    "SyntheticFrame",
    "SyntheticScene",
    "load_motion",
    "resolve_rig",
    "place_occluders",
    "place_people",
    "write_synthetic_bag",
    "convert_synthetic",
]

BUILTIN_MOTION = Path(__file__).resolve().parents[1] / "data" / "motion" / "h36m_S11_walking_1_500.npz"
_NS = 1_000_000_000


@dataclass(frozen=True)
class Motion:
    """A motion clip: joints (F, J, 3) world metres (Z up), frame rate (Hz), source text, name."""

    joints: np.ndarray
    fps: float
    source: str
    name: str

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[0])


def _real_array(value: np.ndarray, path: Path, key: str) -> np.ndarray:
    if value.dtype.kind not in "biuf":
        raise MvposeError(f"motion file '{path}': field '{key}' must be real numbers, got dtype {value.dtype}")
    return value.astype(np.float64)


def load_motion(path: str | Path = "builtin", skeleton: Skeleton = H36M17) -> Motion:
    """Read a motion ``.npz`` (``joints_3d_mm`` (F, J, 3) mm) as metres; ``'builtin'`` is the shipped clip.

    Raises MvposeError naming the file for a missing file, a missing or malformed field.
    """
    path = BUILTIN_MOTION if str(path) == "builtin" else Path(path)
    data = load_npz(path, "motion")
    if "joints_3d_mm" not in data:
        raise MvposeError(f"motion file '{path}' has no field 'joints_3d_mm' (has {', '.join(data)})")
    joints_mm = _real_array(data["joints_3d_mm"], path, "joints_3d_mm")
    fps = _real_array(data["fps"], path, "fps") if "fps" in data else np.float64(50.0)
    if fps.size != 1:
        raise MvposeError(f"motion file '{path}': field 'fps' must be one number, got shape {fps.shape}")
    fps = float(fps.reshape(()))
    source = str(data["source"]) if "source" in data else path.name
    if joints_mm.ndim != 3 or joints_mm.shape[1:] != (skeleton.num_joints, 3) or joints_mm.shape[0] == 0:
        raise MvposeError(f"motion file '{path}': field 'joints_3d_mm' must be (F, {skeleton.num_joints}, 3), "
                          f"got {joints_mm.shape}")
    if not np.isfinite(fps) or fps <= 0:
        raise MvposeError(f"motion file '{path}': field 'fps' must be positive, got {fps}")
    return Motion(joints_mm / 1000.0, fps, source, path.stem)


def resolve_rig(spec: str | Path) -> CameraRig:
    """A rig from a calibration file of any supported format, or ``h36m:S9`` (shipped ``h36m_S9``)."""
    text = str(spec)
    if text.startswith("h36m:"):
        return load_shipped_rig(f"h36m_{text.split(':', 1)[1]}")
    if not Path(text).exists() and ":" not in text and "/" not in text:
        return load_shipped_rig(text)
    return load_rig(text)


def place_occluders(count: int, motion: Motion, rig: CameraRig, seed: int = 0) -> tuple[Occluder, ...]:
    """``count`` pillars standing between the person's walking area and the cameras (in turn).

    Each pillar sits just outside the area the pelvis covers, on the floor line
    to camera ``k % V``, so it hides the legs, sometimes more, in some views.
    """
    rng = np.random.default_rng(seed)
    pelvis = motion.joints[:, 0, :2]
    pelvis = pelvis[np.isfinite(pelvis).all(axis=1)]
    centre = pelvis.mean(axis=0) if len(pelvis) else np.zeros(2)
    reach = float(np.linalg.norm(pelvis - centre, axis=1).max()) if len(pelvis) else 0.0
    occluders = []
    for k in range(count):
        towards = rig[k % len(rig)].center[:2] - centre
        towards /= max(np.linalg.norm(towards), 1e-9)
        side = np.array([-towards[1], towards[0]])
        xy = centre + towards * (reach + 0.5 + rng.uniform(0.0, 0.6)) + side * rng.uniform(-0.4, 0.4)
        width, depth, height = rng.uniform(0.25, 0.4), rng.uniform(0.25, 0.4), rng.uniform(0.5, 1.1)
        occluders.append(Occluder((float(xy[0]), float(xy[1]), height / 2), (width, depth, height)))
    return tuple(occluders)


def _in_view(rig: CameraRig, joints: np.ndarray) -> np.ndarray:
    """(F,) frames whose joints (F, J, 3) are all inside every camera's image."""
    uv = rig.project(joints)  # (V, F, J, 2)
    inside = np.stack([cam.in_image(uv[v]) & np.isfinite(uv[v]).all(axis=-1) for v, cam in enumerate(rig)])
    return inside.all(axis=(0, 2))


def place_people(motions: list[Motion], rig: CameraRig, gap_m: float = 0.8, step_m: float = 0.25,
                 reach_m: float = 3.0) -> list[Motion]:
    """The people of a scene of several clips, placed apart (module docstring); the first one unchanged.

    Candidate spots are a ``step_m`` grid up to ``reach_m`` from the first clip's mean pelvis; a spot
    counts when the moved pelvis keeps ``gap_m`` from every placed pelvis at every frame and the body
    stays in every image in at least 95 % of the frames. Raises MvposeError when a clip fits nowhere.
    """
    first = motions[0]
    frames, placed = first.num_frames, [first]
    centre = np.nanmean(first.joints[:, 0, :2], axis=0)
    ticks = np.arange(-reach_m, reach_m + 1e-9, step_m)
    spots = np.stack(np.meshgrid(ticks, ticks), axis=-1).reshape(-1, 2)
    spots = spots[np.argsort(np.linalg.norm(spots, axis=1), kind="stable")] + centre
    for motion in motions[1:]:
        joints = resample_motion(motion.joints, motion.fps, first.fps, frames / first.fps)
        home = joints[:, :1, :2] - np.nanmean(joints[:, 0, :2], axis=0)  # pelvis path around the origin
        others = np.stack([p.joints[:, 0, :2] for p in placed])  # (K, F, 2)
        paths = home[None, :, 0] + spots[:, None]  # (S, F, 2)
        apart = (np.linalg.norm(paths[:, None] - others[None], axis=-1) >= gap_m).all(axis=(1, 2))
        chosen = None
        for k in np.flatnonzero(apart):
            moved = joints.copy()
            moved[..., :2] += spots[k] - np.nanmean(joints[:, 0, :2], axis=0)
            if _in_view(rig, moved).mean() >= 0.95:
                chosen = moved
                break
        if chosen is None:
            raise MvposeError(f"motion '{motion.name}': no place within {reach_m} m keeps {gap_m} m from the "
                              f"other people and stays in view of every camera")
        placed.append(Motion(chosen, first.fps, motion.source, motion.name))
    return placed


@dataclass
class SyntheticFrame:
    """One rendered capture: stamp (ns), V images (H, W, 3) uint8, joints (J, 3) m, uv (V, J, 2), visible (V, J).

    In a scene of several people, joints / uv / visible are person 0's, and people_3d (P, J, 3),
    people_2d (V, P, J, 2), people_visible (V, P, J) hold everyone (None with one person).
    """

    stamp_ns: int
    images: list[np.ndarray]
    joints_3d: np.ndarray
    keypoints_2d: np.ndarray
    visibility: np.ndarray
    people_3d: np.ndarray | None = None
    people_2d: np.ndarray | None = None
    people_visible: np.ndarray | None = None


@dataclass
class SyntheticScene:
    """A motion clip seen by a rig, with optional occluders and a body style; ``others``: more people
    (placed by ``place_people``: the motion's rate, at least its frames).
    """

    rig: CameraRig
    motion: Motion
    occluders: tuple[Occluder, ...] = ()
    style: BodyStyle = field(default_factory=BodyStyle)
    skeleton: Skeleton = H36M17
    start_time: float = 0.0
    others: tuple[Motion, ...] = ()

    @property
    def num_people(self) -> int:
        return 1 + len(self.others)

    def frame_indices(self, num_frames: int | None = None, stride: int = 1, start: int = 0) -> np.ndarray:
        """Motion frame indices used: ``start``, ``start + stride``, ... (at most ``num_frames``)."""
        if stride < 1 or start < 0:
            raise MvposeError(f"synthetic scene: stride must be >= 1 and start >= 0 (got {stride}, {start})")
        indices = np.arange(start, self.motion.num_frames, stride)
        if len(indices) == 0:
            raise MvposeError(f"synthetic scene: start {start} is past the motion's {self.motion.num_frames} frames")
        return indices if num_frames is None else indices[: max(0, int(num_frames))]

    def ground_truth(self, indices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(joints (F, J, 3) m, uv (F, V, J, 2) px, visible (F, V, J) bool) for motion frames ``indices``."""
        joints = self.motion.joints[np.asarray(indices)]
        uv, visible = joint_visibility(self.rig, joints, self.occluders)
        return joints, np.moveaxis(uv, 0, 1), np.moveaxis(visible, 0, 1)

    def stamp_ns(self, index: int) -> int:
        """Capture time of motion frame ``index`` (ns)."""
        return int(round((self.start_time + index / self.motion.fps) * _NS))

    def render(self, joints: np.ndarray) -> list[np.ndarray]:
        """V images of the body at ``joints`` (J, 3), or of the bodies (P, J, 3)."""
        return [render_view(cam, joints, self.skeleton, self.occluders, self.style) for cam in self.rig]

    def people_ground_truth(self, indices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Everyone's (joints (F, P, J, 3) m, uv (F, V, P, J, 2) px, visible (F, V, P, J)) for ``indices``."""
        joints = np.stack([m.joints[np.asarray(indices)] for m in (self.motion, *self.others)], axis=1)
        uv, visible = joint_visibility(self.rig, joints, self.occluders)
        return joints, np.moveaxis(uv, 0, 1), np.moveaxis(visible, 0, 1)

    def frames(self, num_frames: int | None = None, stride: int = 1, start: int = 0,
               chunk: int = 64) -> Iterator[SyntheticFrame]:
        """Rendered frames in time order; ground truth is computed ``chunk`` frames at a time."""
        indices = self.frame_indices(num_frames, stride, start)
        for begin in range(0, len(indices), chunk):
            part = indices[begin:begin + chunk]
            if self.others:
                people, puv, pvis = self.people_ground_truth(part)
                for k, index in enumerate(part):
                    yield SyntheticFrame(self.stamp_ns(int(index)), self.render(people[k]), people[k, 0],
                                         puv[k, :, 0], pvis[k, :, 0], people[k], puv[k], pvis[k])
                continue
            joints, uv, visible = self.ground_truth(part)
            for k, index in enumerate(part):
                yield SyntheticFrame(self.stamp_ns(int(index)), self.render(joints[k]), joints[k], uv[k], visible[k])


def write_synthetic_bag(
    out: str | Path,
    scene: SyntheticScene,
    num_frames: int | None = None,
    stride: int = 1,
    start: int = 0,
    storage: str = "sqlite3",
    compression: str = "none",
    image_format: str = "jpeg",
    jpeg_quality: int = DEFAULT_JPEG_QUALITY,
    progress: bool = False,
    metadata: Mapping[str, object] | None = None,
) -> int:
    """Render ``scene`` into a bag at ``out`` (layout: ``bag_schema``); returns the frame count.

    The bag holds images, camera infos, 3D and 2D ground truth (visibility as
    z of the 2D poses), the rig and ``/dataset/metadata``; a scene of several people
    adds everyone's ground truth (``bag_schema``) and ``people`` (their clip names) to the metadata.
    """
    total = len(scene.frame_indices(num_frames, stride, start))
    info = {"subject": "synthetic", "action": scene.motion.name, "subaction": "", "fps": scene.motion.fps / stride,
            "source": f"synthetic render of {scene.motion.source}", "occluders": len(scene.occluders)}
    if scene.others:
        info["people"] = [m.name for m in (scene.motion, *scene.others)]
    info.update(metadata or {})
    with BagWriter(out, scene.rig, storage=storage, compression=compression, with_3d=True, with_2d=True,
                   image_format=image_format, jpeg_quality=jpeg_quality,
                   progress=progress, total_frames=total, with_people=bool(scene.others)) as writer:
        for frame in scene.frames(num_frames, stride, start):
            people_vis = None if frame.people_visible is None else frame.people_visible.astype(np.float64)
            writer.write_frame(frame.stamp_ns, frame.images, frame.joints_3d, frame.keypoints_2d,
                               frame.visibility.astype(np.float64), metadata=info, people_3d=frame.people_3d,
                               people_2d=frame.people_2d, people_visibility=people_vis)
        return writer.frames_written


def convert_synthetic(
    out: str | Path,
    motion: str | Path | list[str | Path] = "builtin",
    rig: str | Path = "h36m:S9",
    num_frames: int | None = None,
    stride: int = 1,
    start: int = 0,
    scale: float = 1.0,
    occluders: int = 0,
    seed: int = 0,
    start_time: float = 0.0,
    storage: str = "sqlite3",
    compression: str = "none",
    image_format: str = "jpeg",
    jpeg_quality: int = DEFAULT_JPEG_QUALITY,
    progress: bool = False,
) -> tuple[int, CameraRig]:
    """``mvpose convert synthetic``: ``motion`` through ``rig`` (scaled images, ``occluders`` pillars) into a bag.

    Several motions (a list) make a scene of several people, one per clip (``place_people``).
    Returns (frames written, rig used); MvposeError names the parameter that is out of range.
    """
    if not (0.0 < scale <= 4.0):
        raise MvposeError(f"parameter '--scale' must be in (0, 4], got {scale}")
    if occluders < 0:
        raise MvposeError(f"parameter '--occluders' must be >= 0, got {occluders}")
    cameras = resolve_rig(rig)
    if scale != 1.0:
        cameras = cameras.scaled(scale)
    motions = [motion] if isinstance(motion, (str, Path)) else list(motion)
    if not motions:
        raise MvposeError("parameter '--motion' needs at least one motion file")
    people = [load_motion(m) for m in motions]
    people = place_people(people, cameras) if len(people) > 1 else people
    clip = people[0]
    scene = SyntheticScene(cameras, clip, place_occluders(occluders, clip, cameras, seed=seed), start_time=start_time,
                           others=tuple(people[1:]))
    count = write_synthetic_bag(out, scene, num_frames, stride, start, storage=storage, compression=compression,
                                image_format=image_format, jpeg_quality=jpeg_quality,
                                progress=progress)
    return count, cameras
