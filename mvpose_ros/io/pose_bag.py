"""A bag of 3D poses alone, in the layout ``mvpose quality`` reads (as a graph recording of /human_pose_3d)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mvpose_ros.errors import MvposeError

__all__ = ["write_pose_bag"]


def write_pose_bag(path: Path, rig, stamps: np.ndarray, poses: np.ndarray) -> None:
    """A bag with ``/rig/calibration`` and one ``/human_pose_3d`` PoseArray per stamp (NaN joints kept).

    rig None: no rig topic (as a graph recording, whose rig lives in the input bag); frame ``world``.
    """
    from rosbags.rosbag2 import Writer, WriterError

    from mvpose_ros.core.calibration.rig_yaml import rig_yaml_text
    from mvpose_ros.io import bag_schema as schema
    from mvpose_ros.io.bag_writer import pose_array_message

    if path.exists():
        raise MvposeError(f"--poses: '{path}' exists already; choose a new output path")
    ts = schema.typestore()
    T = ts.types
    world = "world" if rig is None else rig.world_frame
    try:
        with Writer(path, version=Writer.VERSION_LATEST) as writer:
            pose_conn = writer.add_connection("/human_pose_3d", schema.POSE_ARRAY_TYPE, typestore=ts)
            if rig is not None:
                rig_conn = writer.add_connection(schema.RIG_TOPIC, schema.STRING_TYPE, typestore=ts,
                                                 offered_qos_profiles=[schema.topic_qos(schema.RIG_TOPIC)])
                first = int(stamps[0]) if len(stamps) else 0
                writer.write(rig_conn, first, ts.serialize_cdr(T[schema.STRING_TYPE](data=rig_yaml_text(rig)),
                                                               schema.STRING_TYPE))
            for stamp, joints in zip(stamps, poses):
                msg = pose_array_message(ts, int(stamp), world, joints)
                writer.write(pose_conn, int(stamp), ts.serialize_cdr(msg, schema.POSE_ARRAY_TYPE))
    except (WriterError, OSError) as exc:
        raise MvposeError(f"cannot write bag '{path}': {exc}") from exc
