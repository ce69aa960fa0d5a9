"""Serialized sensor_msgs/Image: header fields read from real rclpy CDR bytes, re-stamping, bad bytes."""

import struct

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402

from mvpose_ros.errors import MvposeError  # noqa: E402
from mvpose_ros.ros.convert import array_to_image  # noqa: E402
from mvpose_ros.ros.image_cdr import parse_image, restamp  # noqa: E402
from mvpose_ros.ros.sync import ns_to_stamp  # noqa: E402

TOPIC = "/cam_0/image_raw"
STAMP = 1_700_000_123_456_789_012


def image_bytes(frame_id="cam_0_optical_frame", encoding="rgb8", shape=(5, 7, 3), dtype=np.uint8) -> bytes:
    pixels = np.arange(np.prod(shape)).reshape(shape).astype(dtype)
    return serialize_message(array_to_image(pixels, encoding, frame_id, ns_to_stamp(STAMP)))


@pytest.mark.parametrize("frame_id", ["", "a", "ab", "abc", "abcd", "cam_0_optical_frame"])
@pytest.mark.parametrize("encoding, shape, dtype", [("rgb8", (5, 7, 3), np.uint8), ("mono16", (3, 9, 1), np.uint16),
                                                    ("32FC17", (4, 4, 17), np.float32)])
def test_fields_match_rclpy_for_every_string_alignment(frame_id, encoding, shape, dtype):
    raw = image_bytes(frame_id, encoding, shape, dtype)
    msg = deserialize_message(raw, Image)
    image = parse_image(raw, TOPIC)
    assert image.raw is raw
    assert (image.stamp_ns, image.frame_id, image.height, image.width, image.encoding, image.step) == (
        STAMP, msg.header.frame_id, msg.height, msg.width, msg.encoding, msg.step)


def test_restamp_changes_only_the_stamp():
    raw = image_bytes()
    moved = restamp(raw, 42 * 10**9 + 7)
    msg, before = deserialize_message(moved, Image), deserialize_message(raw, Image)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (42, 7)
    assert msg.header.frame_id == before.header.frame_id and bytes(msg.data) == bytes(before.data)
    assert len(moved) == len(raw) and parse_image(moved, TOPIC).stamp_ns == 42 * 10**9 + 7


def big_endian_image(frame_id=b"cam\0", encoding=b"mono8\0", height=2, width=3, step=3, data=b"abcdef") -> bytes:
    """A plain CDR big-endian Image written by hand (rclpy writes little endian only)."""
    def pad(buf: bytes) -> bytes:
        return buf + b"\0" * ((-(len(buf) - 4)) % 4)
    out = b"\x00\x00\x00\x00" + struct.pack(">iI", 3, 4)
    out = pad(out) + struct.pack(">I", len(frame_id)) + frame_id
    out = pad(out) + struct.pack(">II", height, width)
    out = pad(out) + struct.pack(">I", len(encoding)) + encoding + b"\x01"
    out = pad(out) + struct.pack(">I", step)
    return pad(out) + struct.pack(">I", len(data)) + data


def test_big_endian_cdr_is_read_and_restamped_in_its_own_byte_order():
    raw = big_endian_image()
    image = parse_image(raw, TOPIC)
    assert (image.stamp_ns, image.frame_id, image.height, image.width, image.encoding) == (3 * 10**9 + 4, "cam", 2, 3,
                                                                                          "mono8")
    assert parse_image(restamp(raw, 5 * 10**9 + 6), TOPIC).stamp_ns == 5 * 10**9 + 6


@pytest.mark.parametrize("mutate, message", [
    (lambda raw: raw[:3], "has no CDR header"),
    (lambda raw: b"\x00\x03" + raw[2:], "unsupported CDR encapsulation 0x0003"),
    (lambda raw: raw[:10], "truncated in field 'header.stamp.nanosec'"),
    (lambda raw: raw[:20], "truncated in field 'header.frame_id'"),
    (lambda raw: raw[:-50], "announces 105 data bytes but holds 55"),
])
def test_bad_bytes_name_the_topic_and_the_field(mutate, message):
    with pytest.raises(MvposeError, match=f"^{TOPIC}: .*{message}"):
        parse_image(mutate(image_bytes()), TOPIC)


def test_inconsistent_fields_are_refused_like_a_deserialized_image():
    with pytest.raises(MvposeError, match=f"^{TOPIC}: unsupported image encoding 'yuv9'"):
        parse_image(big_endian_image(encoding=b"yuv9\0"), TOPIC)
    with pytest.raises(MvposeError, match=f"^{TOPIC}: image data \\(6 bytes, step 3\\) does not hold 3x4 mono8"):
        parse_image(big_endian_image(height=4), TOPIC)
    with pytest.raises(MvposeError, match="field 'encoding' is not a NUL-terminated string"):
        parse_image(big_endian_image(encoding=b"mono8"), TOPIC)
    with pytest.raises(MvposeError, match="field 'header.frame_id' is not UTF-8"):
        parse_image(big_endian_image(frame_id=b"\xff\xfe\0"), TOPIC)


def test_random_corruption_gives_clean_errors_only():
    rng = np.random.default_rng(11)
    raw = image_bytes(shape=(6, 6, 3))
    outcomes = {"parsed": 0, "refused": 0}
    for _ in range(3000):
        buf = bytearray(raw[:rng.integers(0, len(raw) + 1)])
        for pos in rng.integers(0, max(len(buf), 1), size=rng.integers(0, 4)):
            if buf:
                buf[pos] = rng.integers(0, 256)
        try:
            parse_image(bytes(buf), TOPIC)
            outcomes["parsed"] += 1
        except MvposeError as exc:
            assert str(exc).startswith(TOPIC)
            outcomes["refused"] += 1
    assert outcomes["parsed"] > 0 and outcomes["refused"] > 0
