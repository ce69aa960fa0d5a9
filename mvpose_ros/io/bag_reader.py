"""Read an mvpose dataset bag (layout: ``bag_schema``) back as synchronized frames.

Streams: one frame's messages are held at a time, so memory is flat in the
sequence length. Frames are the capture stamps at which every camera has an
image; a stamp some camera misses is skipped and counted in
``BagReader.incomplete_frames``. Images come from each camera's ``/cam_<i>/image_raw`` (raw Image) or,
when a bag has none, ``/cam_<i>/image_raw/compressed`` (JPEG or PNG, decoded here to RGB). A compressed
image's header (format, JPEG/PNG size against the rig) is checked as its frame is read, its pixels
are decoded when first used (``LazyImages``: a 1080x1920 JPEG costs about 8 ms), so a reader of the
small topics never pays for them and a JPEG corrupt inside raises where it is used; raw images are
views of their message, read at once. ``frames(images=False)`` does not even keep the image messages.

Anything wrong with the bag (missing or truncated files, corrupt storage,
undecodable messages, images that disagree with the rig) raises MvposeError
naming the bag and the problem.
"""

from __future__ import annotations

import json
import sqlite3
import struct
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType

import apsw
import numpy as np
import yaml
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.serde import SerdeError

from mvpose_ros.core.calibration.rig_yaml import rig_from_dict
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.errors import MvposeError
from mvpose_ros.io import bag_schema as schema
from mvpose_ros.io.image_codec import check_format, compressed_size, decode_compressed

if sys.version_info >= (3, 14):
    from compression.zstd import ZstdError
else:
    from backports.zstd import ZstdError

__all__ = ["BagReader", "BagFrame", "LazyImages", "read_rig"]

#: What a damaged bag makes rosbags, sqlite, zstd or the CDR decoder raise.
_DAMAGE = (
    ReaderError, OSError, sqlite3.Error, apsw.Error, struct.error, ValueError, IndexError, KeyError, EOFError,
    TypeError, AttributeError, UnicodeDecodeError, yaml.YAMLError, RuntimeError, ArithmeticError, MemoryError,
    ZstdError, SerdeError,
)


class LazyImages(Sequence):
    """A frame's V images, each decoded on first access and then kept (indexing, iteration, ``len``)."""

    def __init__(self, decode: Callable[[int], np.ndarray], ready: Sequence[np.ndarray | None]) -> None:
        self._decode = decode
        self._images: list[np.ndarray | None] = list(ready)  # None: not decoded yet

    def __len__(self) -> int:
        return len(self._images)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return tuple(self[i] for i in range(*index.indices(len(self))))
        if self._images[index] is None:
            self._images[index] = self._decode(index % len(self))
        return self._images[index]

    def __repr__(self) -> str:
        return f"LazyImages({len(self)} images, {sum(i is not None for i in self._images)} decoded)"


@dataclass
class BagFrame:
    """One synchronized capture.

    stamp_ns: capture time, ns. images: V arrays (H, W, 3) uint8 RGB in rig order, decoded on first
    access (``LazyImages``; empty when the reader was asked for no images).
    camera_infos: V dicts of CameraInfo fields (width, height, distortion_model, d, k, r, p, frame_id).
    joints_3d: (J, 3) world metres or None. keypoints_2d: (V, J, 2) pixels or None;
    visibility: (V, J) or None. metadata: the latest ``/dataset/metadata`` (dict, may be empty).
    """

    stamp_ns: int
    images: Sequence[np.ndarray]
    camera_infos: tuple[dict, ...]
    joints_3d: np.ndarray | None = None
    keypoints_2d: np.ndarray | None = None
    visibility: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)


@contextmanager
def _damage_as_error(path: Path, what: str):
    try:
        yield
    except MvposeError:
        raise
    except FileNotFoundError as exc:
        raise MvposeError(f"bag '{path}': {what}: a file is missing ({exc})") from exc
    except _DAMAGE as exc:
        raise MvposeError(f"bag '{path}' is corrupt or truncated: {what} failed ({type(exc).__name__}: {exc})") from exc


def _positions(msg: object) -> np.ndarray:
    """PoseArray positions as (N, 3) float64."""
    return np.array([[p.position.x, p.position.y, p.position.z] for p in msg.poses], dtype=np.float64).reshape(-1, 3)


class BagReader:
    """Open a bag written in the mvpose layout; use as a context manager.

    ``rig``: the CameraRig from ``/rig/calibration``. ``num_frames``: image
    count of camera 0. ``frames()``: iterator of BagFrame in time order.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._reader: Reader | None = None
        self.rig: CameraRig | None = None
        self.incomplete_frames = 0
        self.image_topics: list[str] = []

    def __enter__(self) -> BagReader:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None):
        self.close()

    def open(self) -> None:
        """Open the bag, check its topics and read the rig."""
        if not self.path.exists():
            raise MvposeError(f"bag '{self.path}' does not exist")
        with _damage_as_error(self.path, "opening"):
            reader = Reader(self.path)
            reader.open()
        self._reader = reader
        try:
            self._check_topics()
            self.rig = self._read_rig()
            found = [[t for t in schema.image_topics(i).values() if t in self._topics] for i in range(len(self.rig))]
            missing = [schema.image_topic(i) for i, topics in enumerate(found) if not topics]
            if missing:
                raise MvposeError(f"bag '{self.path}': rig has {len(self.rig)} cameras but topic(s) "
                                  f"{', '.join(missing)} (or their /compressed) are missing")
            self.image_topics = [topics[0] for topics in found]
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        if self._reader is not None:
            reader, self._reader = self._reader, None
            with _damage_as_error(self.path, "closing"):
                reader.close()

    @property
    def _topics(self) -> dict:
        return {c.topic: c for c in self._reader.connections}

    def _check_topics(self) -> None:
        topics = self._topics
        odd = [name for name in topics if not isinstance(name, str)]
        if odd:  # metadata.yaml is plain YAML: a damaged one can hold numbers where names belong
            raise MvposeError(f"bag '{self.path}' is corrupt: metadata.yaml lists topic names that are not text: {odd}")
        if schema.RIG_TOPIC not in topics:
            raise MvposeError(f"bag '{self.path}' has no topic {schema.RIG_TOPIC}: not written in the mvpose layout "
                              f"(topics: {', '.join(sorted(topics)) or 'none'})")

    @property
    def topics(self) -> list[str]:
        """Topic names in the bag."""
        return sorted(self._topics)

    @property
    def num_frames(self) -> int:
        return int(self._topics[self.image_topics[0]].msgcount)

    def _read_rig(self) -> CameraRig:
        conn = self._topics[schema.RIG_TOPIC]
        source = f"bag '{self.path}' topic {schema.RIG_TOPIC}"
        with _damage_as_error(self.path, f"reading {schema.RIG_TOPIC}"):
            for _, _, raw in self._reader.messages([conn]):
                text = schema.typestore().deserialize_cdr(raw, schema.STRING_TYPE).data
                return rig_from_dict(yaml.safe_load(text), source)
        raise MvposeError(f"{source} holds no message")

    def frames(self, images: bool = True) -> Iterator[BagFrame]:
        """Synchronized frames in time order (see module docstring); ``images=False``: none decoded."""
        if self._reader is None:
            raise MvposeError(f"bag '{self.path}' is not open")
        n_views = len(self.rig)
        roles: dict[str, tuple[str, int]] = {schema.METADATA_TOPIC: ("meta", 0), schema.GT_3D_TOPIC: ("gt3d", 0)}
        for i in range(n_views):
            roles[self.image_topics[i]] = ("image", i)
            roles[schema.camera_info_topic(i)] = ("info", i)
            roles[schema.keypoints_2d_topic(i)] = ("kp2d", i)
        connections = [c for c in self._reader.connections if c.topic in roles]
        metadata: dict = {}
        pending: dict[tuple[str, int], object] = {}
        stamp, seen = None, 0
        with _damage_as_error(self.path, "reading messages"):
            for conn, timestamp, raw in self._reader.messages(connections):
                if timestamp != stamp:
                    if pending:
                        frame = self._assemble(stamp, pending, metadata, images)
                        if frame is not None:
                            yield frame
                    pending, stamp = {}, timestamp
                role = roles[conn.topic]
                if role[0] == "image" and not images:
                    pending[role] = None
                    seen += role == ("image", 0)
                    continue
                msg = schema.typestore().deserialize_cdr(raw, conn.msgtype)
                if role[0] == "meta":
                    metadata = self._parse_metadata(msg.data)
                else:
                    pending[role] = msg
                seen += role == ("image", 0)
            if pending:
                frame = self._assemble(stamp, pending, metadata, images)
                if frame is not None:
                    yield frame
        if seen != self.num_frames:
            raise MvposeError(f"bag '{self.path}' is truncated: {self.image_topics[0]} holds {seen} messages but "
                              f"metadata.yaml lists {self.num_frames}")

    def _parse_metadata(self, text: str) -> dict:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise MvposeError(f"bag '{self.path}' topic {schema.METADATA_TOPIC}: not JSON ({exc})") from exc
        if not isinstance(data, dict):
            raise MvposeError(f"bag '{self.path}' topic {schema.METADATA_TOPIC}: JSON must be an object")
        return data

    def _assemble(self, stamp: int, pending: dict, metadata: dict, decode: bool = True) -> BagFrame | None:
        n_views = len(self.rig)
        if any(("image", i) not in pending for i in range(n_views)):
            self.incomplete_frames += 1
            return None
        images = self._lazy_images([pending[("image", i)] for i in range(n_views)]) if decode else ()
        infos = tuple(self._info(pending.get(("info", i)), i) for i in range(n_views))
        gt = pending.get(("gt3d", 0))
        joints_3d = _positions(gt) if gt is not None else None
        keypoints_2d = visibility = None
        if all(("kp2d", i) in pending for i in range(n_views)):
            stacked = np.stack([_positions(pending[("kp2d", i)]) for i in range(n_views)])
            keypoints_2d, visibility = stacked[..., :2], stacked[..., 2]
        return BagFrame(stamp, images, infos, joints_3d, keypoints_2d, visibility, dict(metadata))

    def _lazy_images(self, messages: list) -> LazyImages:
        """Raw images now (views), compressed ones header-checked now and decoded on first access."""
        ready = []
        for index, msg in enumerate(messages):
            if hasattr(msg, "format"):
                self._check_compressed(msg, index)
                ready.append(None)
            else:
                ready.append(self._image(msg, index))
        return LazyImages(lambda i: self._image(messages[i], i), ready)

    def _check_compressed(self, msg: object, index: int) -> None:
        camera, topic = self.rig[index], self.image_topics[index]
        where = f"bag '{self.path}' topic {topic}"
        check_format(msg.format, where)
        w, h = compressed_size(memoryview(np.asarray(msg.data, dtype=np.uint8)), where)
        if (w, h) != (camera.width, camera.height):
            raise MvposeError(f"{where}: image is {w}x{h} but the rig's camera '{camera.name}' is "
                              f"{camera.width}x{camera.height}")

    def _image(self, msg: object, index: int) -> np.ndarray:
        camera = self.rig[index]
        topic = self.image_topics[index]
        if hasattr(msg, "format"):  # CompressedImage
            where = f"bag '{self.path}' topic {topic}"
            image = decode_compressed(np.asarray(msg.data, dtype=np.uint8), msg.format, where)
            if image.shape[:2] != (camera.height, camera.width):
                raise MvposeError(f"bag '{self.path}' topic {topic}: image is {image.shape[1]}x{image.shape[0]} but "
                                  f"the rig's camera '{camera.name}' is {camera.width}x{camera.height}")
            return image
        h, w, step = int(msg.height), int(msg.width), int(msg.step)
        if msg.encoding not in ("rgb8", "bgr8"):
            raise MvposeError(f"bag '{self.path}' topic {topic}: encoding '{msg.encoding}' is not rgb8 or bgr8")
        if (w, h) != (camera.width, camera.height):
            raise MvposeError(f"bag '{self.path}' topic {topic}: image is {w}x{h} but the rig's camera "
                              f"'{camera.name}' is {camera.width}x{camera.height}")
        data = np.asarray(msg.data, dtype=np.uint8)
        if step < 3 * w or data.size != step * h:
            raise MvposeError(f"bag '{self.path}' topic {topic}: image data has {data.size} bytes, "
                              f"expected step {step} x height {h} with step >= {3 * w}")
        image = data.reshape(h, step)[:, : 3 * w].reshape(h, w, 3)
        return image[..., ::-1] if msg.encoding == "bgr8" else image

    def _info(self, msg: object | None, index: int) -> dict:
        if msg is None:
            return self.rig[index].to_camera_info()
        return {
            "width": int(msg.width), "height": int(msg.height), "distortion_model": msg.distortion_model,
            "d": np.asarray(msg.d).tolist(), "k": np.asarray(msg.k).tolist(), "r": np.asarray(msg.r).tolist(),
            "p": np.asarray(msg.p).tolist(), "frame_id": msg.header.frame_id,
        }


def read_rig(path: str | Path) -> CameraRig:
    """The rig stored in bag ``path`` (``/rig/calibration``)."""
    with BagReader(path) as reader:
        return reader.rig
