"""A copy of a bag whose cameras are not hardware-synchronized: per-camera clock offsets and capture jitter.

Real rigs of USB or network cameras trigger each camera on its own clock: camera ``i`` captures frame
``k`` at ``t_k + o_i + j_ik``, a fixed offset ``o_i`` plus a few ms of jitter. ``retime_cameras``
rewrites every message of ``/cam_<i>/...`` (images, camera infos, 2D keypoints; header stamp and bag
time alike, one draw per camera and frame so an image and its camera_info keep one stamp) and copies
every other topic (ground truth, rig, metadata) unchanged, so the ground truth stays on the mocap's
clock. Seeded, so a test and a benchmark see the same draws. Pixels are not re-rendered: the
ground-truth 2D stage draws each view at its own time (``fusion_node``), image stages see the frame's
pixels under the shifted stamp. The messages are sorted by their new time in memory (test and
benchmark bags, not multi-GB recordings).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mvpose_ros.errors import MvposeError
from mvpose_ros.io.bag_schema import typestore

__all__ = ["retime_cameras"]

_CAMERA = re.compile(r"^/cam_(\d+)/")


def _draws(offsets_s: Sequence[float], jitter_s: float, seed: int):
    """Stamp shift (ns) of (camera, original stamp): offset + uniform jitter in [-jitter, jitter], memoized."""
    rng, memo = np.random.default_rng(seed), {}

    def shift(cam: int, stamp_ns: int) -> int:
        if (cam, stamp_ns) not in memo:
            memo[(cam, stamp_ns)] = round((offsets_s[cam] + rng.uniform(-jitter_s, jitter_s)) * 1e9)
        return memo[(cam, stamp_ns)]

    return shift


def retime_cameras(source: str | Path, target: str | Path, offsets_s: Sequence[float], jitter_s: float = 0.0,
                   seed: int = 0) -> dict[str, int]:
    """Copy bag ``source`` to ``target`` with camera ``i``'s messages shifted by ``offsets_s[i]`` + jitter.

    Returns {topic: messages shifted}. Raises MvposeError when a camera has no offset, the source
    cannot be read or the target exists.
    """
    from rosbags.rosbag2 import Reader, Writer

    source, target = Path(source), Path(target)
    if target.exists():
        raise MvposeError(f"retime: output '{target}' already exists")
    if jitter_s < 0:
        raise MvposeError(f"retime: jitter must be >= 0 s, got {jitter_s}")
    shift, store, shifted = _draws(list(offsets_s), float(jitter_s), seed), typestore(), {}
    try:
        reader = Reader(source)
        reader.open()
    except Exception as exc:  # rosbags raises several kinds for a bad bag
        raise MvposeError(f"retime: bag '{source}' cannot be opened ({type(exc).__name__}: {exc})") from exc
    try:
        out = []
        for conn, stamp, raw in reader.messages():
            match = _CAMERA.match(conn.topic)
            if match is None:
                out.append((stamp, conn, bytes(raw)))
                continue
            cam = int(match.group(1))
            if cam >= len(offsets_s):
                raise MvposeError(f"retime: {conn.topic} has no offset (got {len(offsets_s)} offsets)")
            msg = store.deserialize_cdr(raw, conn.msgtype)
            original = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            new = original + shift(cam, original)
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(new, 1_000_000_000)
            out.append((stamp + (new - original), conn, bytes(store.serialize_cdr(msg, conn.msgtype))))
            shifted[conn.topic] = shifted.get(conn.topic, 0) + 1
        out.sort(key=lambda item: item[0])
        with Writer(target, version=Writer.VERSION_LATEST) as writer:
            conns = {c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, rihs01=c.digest,
                                                 offered_qos_profiles=c.ext.offered_qos_profiles)
                     for c in reader.connections}
            for stamp, conn, raw in out:
                writer.write(conns[conn.id], stamp, raw)
    finally:
        reader.close()
    return shifted
