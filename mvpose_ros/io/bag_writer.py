"""Stream synchronized multi-camera frames into a rosbag2 bag (layout: ``bag_schema``).

Uses ``rosbags`` with its own typestore, so no ROS installation is needed.
Memory stays flat in sequence length: every frame is serialized and handed to
the storage as it arrives.

Storages: ``sqlite3`` and ``mcap``. Compression (zstd only, as rosbags offers):
``none``; ``message`` (each message compressed, both storages); ``file`` (the
whole storage file compressed at close, both storages); ``storage`` (mcap's own
chunk compression, mcap only, readable by any mcap tool).

Images: JPEG ``CompressedImage`` on ``/cam_<i>/image_raw/compressed`` by default (``image_format``
"jpeg", ``jpeg_quality`` 90: the shared 100-frame 4-camera 1080x1920 clip is 109 MB instead of 2.5 GB,
bench/results/compressed_images.json), or raw rgb8 ``Image`` on ``/cam_<i>/image_raw`` ("raw").
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType

import numpy as np
from rosbags.rosbag2 import Writer, WriterError
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin

from mvpose_ros.core.calibration.rig_yaml import rig_yaml_text
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.errors import MvposeError
from mvpose_ros.io import bag_schema as schema
from mvpose_ros.io.image_codec import DEFAULT_JPEG_QUALITY, JPEG_FORMAT, encode_jpeg

__all__ = ["BagWriter", "STORAGES", "COMPRESSIONS", "Progress", "pose_array_message"]

STORAGES = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}
COMPRESSIONS = {
    "none": CompressionMode.NONE,
    "message": CompressionMode.MESSAGE,
    "file": CompressionMode.FILE,
    "storage": CompressionMode.STORAGE,
}


class Progress:
    """A one-line stderr progress counter (no dependency); silent when disabled."""

    def __init__(self, total: int | None, label: str, enabled: bool = True, stream=None) -> None:
        self.total, self.label, self.enabled = total, label, enabled
        self.stream = stream or sys.stderr
        self.count = 0
        self._start = time.monotonic()
        self._last = 0.0

    def update(self, n: int = 1) -> None:
        self.count += n
        now = time.monotonic()
        if self.enabled and (now - self._last > 0.5 or self.count == self.total):
            self._last = now
            rate = self.count / max(now - self._start, 1e-9)
            of = f"/{self.total}" if self.total else ""
            self.stream.write(f"\r{self.label}: {self.count}{of} frames ({rate:.1f} frames/s)")
            self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.count:
            self.stream.write("\n")
            self.stream.flush()


def _stamp(ts, stamp_ns: int):
    Time = ts.types["builtin_interfaces/msg/Time"]
    return Time(sec=int(stamp_ns // 1_000_000_000), nanosec=int(stamp_ns % 1_000_000_000))


def _header(ts, stamp_ns: int, frame_id: str):
    return ts.types["std_msgs/msg/Header"](stamp=_stamp(ts, stamp_ns), frame_id=frame_id)


def pose_array_message(ts, stamp_ns: int, frame_id: str, positions: np.ndarray):
    """PoseArray of (J, 3) positions with identity orientations (NaN positions stay NaN)."""
    types = ts.types
    Point, Quaternion, Pose = (
        types["geometry_msgs/msg/Point"], types["geometry_msgs/msg/Quaternion"], types["geometry_msgs/msg/Pose"]
    )
    identity = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
    poses = [Pose(position=Point(x=float(x), y=float(y), z=float(z)), orientation=identity) for x, y, z in positions]
    return types[schema.POSE_ARRAY_TYPE](header=_header(ts, stamp_ns, frame_id), poses=poses)


class BagWriter:
    """Write one synchronized sequence seen by ``rig`` into a new bag at ``path``.

    Use as a context manager; call ``write_frame`` once per capture time, in
    increasing time order. The rig (``/tf_static``, ``/rig/calibration``) is
    written with the first frame. ``with_2d`` / ``with_3d`` declare the
    ground-truth topics up front (rosbag2 lists topics at open); ``with_people``
    declares every person's ground truth of a scene of several people
    (``/humans_3d/ground_truth``, ``/cam_<i>/people_2d_gt``; see ``bag_schema``).

    ``image_format``: "jpeg" (CompressedImage at ``jpeg_quality``) or "raw" (rgb8 Image).

    Raises MvposeError when the bag exists, the storage, compression or image
    format is unknown, or a frame does not match the rig (naming the camera).
    """

    def __init__(
        self,
        path: str | Path,
        rig: CameraRig,
        storage: str = "sqlite3",
        compression: str = "none",
        with_3d: bool = True,
        with_2d: bool = False,
        progress: bool = False,
        total_frames: int | None = None,
        image_format: str = "jpeg",
        jpeg_quality: int = DEFAULT_JPEG_QUALITY,
        with_people: bool = False,
    ) -> None:
        self.path = Path(path)
        if image_format not in schema.IMAGE_FORMATS:
            raise MvposeError(f"image format '{image_format}' is not supported (choose from "
                              f"{', '.join(schema.IMAGE_FORMATS)})")
        if not 1 <= int(jpeg_quality) <= 100:
            raise MvposeError(f"JPEG quality must be in [1, 100], got {jpeg_quality}")
        self.image_format, self.jpeg_quality = image_format, int(jpeg_quality)
        if storage not in STORAGES:
            raise MvposeError(f"bag storage '{storage}' is not supported (choose from {', '.join(STORAGES)})")
        if compression not in COMPRESSIONS:
            known = ", ".join(COMPRESSIONS)
            raise MvposeError(f"bag compression '{compression}' is not supported (choose from {known})")
        if compression == "storage" and storage != "mcap":
            raise MvposeError("bag compression 'storage' needs storage 'mcap' (sqlite3 has no storage compression)")
        if self.path.exists():
            raise MvposeError(f"bag '{self.path}' exists already; choose a new output path")
        self.rig = rig
        self.storage, self.compression = storage, compression
        self.with_3d, self.with_2d, self.with_people = with_3d, with_2d, with_people
        self._progress = Progress(total_frames, f"writing {self.path.name}", enabled=progress)
        self._writer: Writer | None = None
        self._connections: dict[str, object] = {}
        self._infos: list[dict] = []
        self._last_stamp: int | None = None
        self._last_metadata: str | None = None
        self.frames_written = 0

    # --------------------------------------------------------------- lifecycle
    def __enter__(self) -> BagWriter:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None):
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def open(self) -> None:
        """Create the bag and declare every topic with its recorded QoS."""
        ts = schema.typestore()
        writer = Writer(self.path, version=Writer.VERSION_LATEST, storage_plugin=STORAGES[self.storage])
        if self.compression != "none":
            writer.set_compression(COMPRESSIONS[self.compression], CompressionFormat.ZSTD)
        try:
            writer.open()
        except (WriterError, OSError) as exc:
            raise MvposeError(f"cannot create bag '{self.path}': {exc}") from exc
        self._writer = writer
        self._infos = [camera.to_camera_info() for camera in self.rig]
        topics = [(schema.TF_STATIC_TOPIC, schema.TF_TYPE), (schema.RIG_TOPIC, schema.STRING_TYPE),
                  (schema.METADATA_TOPIC, schema.STRING_TYPE)]
        for i in range(len(self.rig)):
            topics.append(self._image_topic(i))
            topics.append((schema.camera_info_topic(i), schema.CAMERA_INFO_TYPE))
            if self.with_2d:
                topics.append((schema.keypoints_2d_topic(i), schema.POSE_ARRAY_TYPE))
            if self.with_people:
                topics.append((schema.people_2d_topic(i), schema.POSE_ARRAY_TYPE))
        if self.with_3d:
            topics.append((schema.GT_3D_TOPIC, schema.POSE_ARRAY_TYPE))
        if self.with_people:
            topics.append((schema.PEOPLE_3D_TOPIC, schema.POSE_ARRAY_TYPE))
        for topic, msgtype in topics:
            self._connections[topic] = writer.add_connection(
                topic, msgtype, typestore=ts, offered_qos_profiles=[schema.topic_qos(topic)]
            )

    def close(self) -> None:
        """Finish the bag (index, metadata.yaml)."""
        self._progress.close()
        if self._writer is not None:
            writer, self._writer = self._writer, None
            writer.close()

    def abort(self) -> None:
        """Stop after an error; the partial bag is left as it is."""
        self._progress.close()
        if self._writer is not None:
            writer, self._writer = self._writer, None
            writer.abort()

    # ----------------------------------------------------------------- writing
    def _image_topic(self, index: int) -> tuple[str, str]:
        """(topic, msgtype) of camera ``index``'s images in this bag's image format."""
        if self.image_format == "raw":
            return schema.image_topic(index), schema.IMAGE_TYPE
        return schema.compressed_image_topic(index), schema.COMPRESSED_IMAGE_TYPE

    def _image_message(self, header, camera, image: np.ndarray):
        types = schema.typestore().types
        if self.image_format == "raw":
            return types[schema.IMAGE_TYPE](
                header=header, height=camera.height, width=camera.width, encoding=schema.IMAGE_ENCODING,
                is_bigendian=0, step=camera.width * 3, data=image.reshape(-1),
            )
        data = np.frombuffer(encode_jpeg(image, self.jpeg_quality), dtype=np.uint8)
        return types[schema.COMPRESSED_IMAGE_TYPE](header=header, format=JPEG_FORMAT, data=data)

    def _write(self, topic: str, stamp_ns: int, msg: object, msgtype: str) -> None:
        data = schema.typestore().serialize_cdr(msg, msgtype)
        self._writer.write(self._connections[topic], stamp_ns, data)

    def _write_rig(self, stamp_ns: int) -> None:
        ts = schema.typestore()
        types = ts.types
        transforms = []
        for camera in self.rig:
            centre, q = camera.pose_in_world()
            transforms.append(types["geometry_msgs/msg/TransformStamped"](
                header=_header(ts, stamp_ns, self.rig.world_frame),
                child_frame_id=camera.frame_id,
                transform=types["geometry_msgs/msg/Transform"](
                    translation=types["geometry_msgs/msg/Vector3"](x=float(centre[0]), y=float(centre[1]),
                                                                    z=float(centre[2])),
                    rotation=types["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]),
                                                                   w=float(q[3])),
                ),
            ))
        self._write(schema.TF_STATIC_TOPIC, stamp_ns, types[schema.TF_TYPE](transforms=transforms), schema.TF_TYPE)
        text = types[schema.STRING_TYPE](data=rig_yaml_text(self.rig))
        self._write(schema.RIG_TOPIC, stamp_ns, text, schema.STRING_TYPE)

    def write_metadata(self, stamp_ns: int, metadata: Mapping[str, object]) -> None:
        """Write ``/dataset/metadata`` (JSON) when it differs from the last one written."""
        text = json.dumps(dict(metadata), sort_keys=True)
        if text != self._last_metadata:
            self._last_metadata = text
            self._write(schema.METADATA_TOPIC, stamp_ns, schema.typestore().types[schema.STRING_TYPE](data=text),
                        schema.STRING_TYPE)

    def write_frame(
        self,
        stamp_ns: int,
        images: Sequence[np.ndarray],
        joints_3d: np.ndarray | None = None,
        keypoints_2d: np.ndarray | None = None,
        visibility: np.ndarray | None = None,
        metadata: Mapping[str, object] | None = None,
        people_3d: np.ndarray | None = None,
        people_2d: np.ndarray | None = None,
        people_visibility: np.ndarray | None = None,
    ) -> None:
        """Write one synchronized frame.

        images: V arrays (H, W, 3) uint8 RGB, H, W as the rig's cameras.
        joints_3d: (J, 3) world metres (NaN = missing); needs ``with_3d``.
        keypoints_2d: (V, J, 2) pixels and visibility (V, J) in [0, 1]; need ``with_2d``.
        metadata: written when it changes (see ``write_metadata``).
        people_3d (P, J, 3) metres, people_2d (V, P, J, 2) pixels and people_visibility (V, P, J): every
        person of a scene of several people; need ``with_people``.
        """
        if self._writer is None:
            raise MvposeError(f"bag '{self.path}' is not open for writing")
        stamp_ns = int(stamp_ns)
        if self._last_stamp is not None and stamp_ns <= self._last_stamp:
            raise MvposeError(
                f"bag '{self.path}': frame stamps must increase ({stamp_ns} ns after {self._last_stamp} ns)"
            )
        if len(images) != len(self.rig):
            raise MvposeError(f"bag '{self.path}': got {len(images)} images for a rig of {len(self.rig)} cameras")
        ts = schema.typestore()
        if self._last_stamp is None:
            self._write_rig(stamp_ns)
        self._last_stamp = stamp_ns
        if metadata is not None:
            self.write_metadata(stamp_ns, metadata)
        for i, (camera, image) in enumerate(zip(self.rig, images)):
            image = np.ascontiguousarray(image)
            if image.dtype != np.uint8 or image.shape != (camera.height, camera.width, 3):
                raise MvposeError(
                    f"bag '{self.path}': image for camera '{camera.name}' is {image.dtype} {image.shape}, "
                    f"expected uint8 ({camera.height}, {camera.width}, 3) as in the rig"
                )
            header = _header(ts, stamp_ns, camera.frame_id)
            topic, msgtype = self._image_topic(i)
            self._write(topic, stamp_ns, self._image_message(header, camera, image), msgtype)
            self._write(schema.camera_info_topic(i), stamp_ns, self._camera_info(i, header), schema.CAMERA_INFO_TYPE)
        if joints_3d is not None:
            joints_3d = np.asarray(joints_3d, dtype=np.float64)
            if not self.with_3d or joints_3d.ndim != 2 or joints_3d.shape[1] != 3:
                raise MvposeError(f"bag '{self.path}': 3D ground truth must be (J, 3) and the writer opened with_3d")
            self._write(schema.GT_3D_TOPIC, stamp_ns, pose_array_message(ts, stamp_ns, self.rig.world_frame, joints_3d),
                        schema.POSE_ARRAY_TYPE)
        if keypoints_2d is not None:
            self._write_2d(stamp_ns, keypoints_2d, visibility)
        if people_3d is not None or people_2d is not None:
            self._write_people(stamp_ns, people_3d, people_2d, people_visibility)
        self.frames_written += 1
        self._progress.update()

    def _camera_info(self, index: int, header) -> object:
        types = schema.typestore().types
        fields = self._infos[index]
        roi = types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        return types[schema.CAMERA_INFO_TYPE](
            header=header, height=fields["height"], width=fields["width"],
            distortion_model=fields["distortion_model"], d=np.asarray(fields["d"], dtype=np.float64),
            k=np.asarray(fields["k"], dtype=np.float64), r=np.asarray(fields["r"], dtype=np.float64),
            p=np.asarray(fields["p"], dtype=np.float64), binning_x=0, binning_y=0, roi=roi,
        )

    def _write_2d(self, stamp_ns: int, keypoints_2d: np.ndarray, visibility: np.ndarray | None) -> None:
        uv = np.asarray(keypoints_2d, dtype=np.float64)
        if not self.with_2d or uv.ndim != 3 or uv.shape[0] != len(self.rig) or uv.shape[2] != 2:
            raise MvposeError(f"bag '{self.path}': 2D ground truth must be (V, J, 2) and the writer opened with_2d")
        vis = np.ones(uv.shape[:2]) if visibility is None else np.asarray(visibility, dtype=np.float64)
        if vis.shape != uv.shape[:2]:
            raise MvposeError(f"bag '{self.path}': visibility must be (V, J) = {uv.shape[:2]}, got {vis.shape}")
        ts = schema.typestore()
        for i, camera in enumerate(self.rig):
            positions = np.concatenate([uv[i], vis[i][:, None]], axis=1)
            msg = pose_array_message(ts, stamp_ns, camera.frame_id, positions)
            self._write(schema.keypoints_2d_topic(i), stamp_ns, msg, schema.POSE_ARRAY_TYPE)

    def _write_people(self, stamp_ns: int, people_3d: np.ndarray | None, people_2d: np.ndarray | None,
                      visibility: np.ndarray | None) -> None:
        """Every person's ground truth as blocks of J poses (``bag_schema``: /humans_3d/ground_truth, people_2d_gt)."""
        if not self.with_people:
            raise MvposeError(f"bag '{self.path}': people ground truth needs the writer opened with_people")
        ts = schema.typestore()
        if people_3d is not None:
            joints = np.asarray(people_3d, dtype=np.float64)
            if joints.ndim != 3 or joints.shape[2] != 3:
                raise MvposeError(f"bag '{self.path}': people 3D ground truth must be (P, J, 3), got {joints.shape}")
            self._write(schema.PEOPLE_3D_TOPIC, stamp_ns,
                        pose_array_message(ts, stamp_ns, self.rig.world_frame, joints.reshape(-1, 3)),
                        schema.POSE_ARRAY_TYPE)
        if people_2d is None:
            return
        uv = np.asarray(people_2d, dtype=np.float64)
        if uv.ndim != 4 or uv.shape[0] != len(self.rig) or uv.shape[3] != 2:
            raise MvposeError(f"bag '{self.path}': people 2D ground truth must be (V, P, J, 2), got {uv.shape}")
        vis = np.ones(uv.shape[:3]) if visibility is None else np.asarray(visibility, dtype=np.float64)
        if vis.shape != uv.shape[:3]:
            raise MvposeError(f"bag '{self.path}': people visibility must be (V, P, J) = {uv.shape[:3]}, "
                              f"got {vis.shape}")
        for i, camera in enumerate(self.rig):
            positions = np.concatenate([uv[i], vis[i][..., None]], axis=-1).reshape(-1, 3)
            msg = pose_array_message(ts, stamp_ns, camera.frame_id, positions)
            self._write(schema.people_2d_topic(i), stamp_ns, msg, schema.POSE_ARRAY_TYPE)
