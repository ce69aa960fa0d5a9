"""sensor_msgs/Image and CompressedImage as serialized CDR bytes: read the header fields, re-stamp, never
touch the pixels.

The sync node forwards camera images unchanged except for their stamp. Deserializing a 1000x1002
rgb8 Image in rclpy and serializing it again costs 6 times what reading the few header fields from
the CDR bytes and patching the 8 stamp bytes does: one copy (bench/results/image_cdr.json).

Layout (plain CDR, XCDR1 or XCDR2, either endianness; Image has no 8-byte members, so both
encodings align alike): 4 bytes encapsulation, then Header (stamp: int32 sec, uint32 nanosec;
frame_id: string), uint32 height, uint32 width, string encoding, uint8 is_bigendian, uint32 step,
sequence<uint8> data. A string is a uint32 length counting its NUL, then the bytes; 4-byte fields
align to 4 from the end of the encapsulation header.

CompressedImage (image_transport's ``compressed`` transport) is Header, string format,
sequence<uint8> data; its width and height come from the JPEG frame header or PNG IHDR inside the
data (``io.image_codec.compressed_size``), so the sync node checks it against its CameraInfo as it
checks a raw Image, and a payload that is not JPEG/PNG is refused by topic before it travels on.
Both start with the Header, so ``restamp`` serves both.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from mvpose_ros.errors import MvposeError
from mvpose_ros.io.image_codec import check_format, compressed_size
from mvpose_ros.ros.convert import check_image_layout

__all__ = ["RawImage", "RawCompressed", "parse_image", "parse_compressed", "restamp"]

#: Encapsulation ids of plain (not parameter-list) CDR: big/little endian, XCDR1 and XCDR2.
_PLAIN_CDR = {0x0000: ">", 0x0001: "<", 0x0006: ">", 0x0007: "<"}


@dataclass(frozen=True)
class RawImage:
    """A serialized Image with its header fields read; ``raw`` is the message exactly as received."""

    raw: bytes
    stamp_ns: int
    frame_id: str
    height: int
    width: int
    encoding: str
    step: int
    compressed = False


@dataclass(frozen=True)
class RawCompressed:
    """A serialized CompressedImage with its header fields and image size read; ``raw`` as received."""

    raw: bytes
    stamp_ns: int
    frame_id: str
    format: str
    width: int
    height: int
    compressed = True


class _Reader:
    """Sequential CDR reads over ``raw`` with errors naming ``topic``."""

    def __init__(self, raw: bytes, topic: str, kind_name: str = "Image") -> None:
        self.name = kind_name
        if len(raw) < 4:
            raise MvposeError(f"{topic}: serialized {kind_name} of {len(raw)} bytes has no CDR header")
        kind = int.from_bytes(raw[:2], "big")
        if kind not in _PLAIN_CDR:
            raise MvposeError(f"{topic}: serialized {kind_name} has unsupported CDR encapsulation 0x{kind:04x}")
        self.raw, self.topic, self.order, self.pos = raw, topic, _PLAIN_CDR[kind], 4

    def _take(self, size: int, what: str) -> bytes:
        if self.pos + size > len(self.raw):
            raise MvposeError(f"{self.topic}: serialized {self.name} is truncated in field '{what}' "
                              f"({len(self.raw)} bytes)")
        chunk = self.raw[self.pos:self.pos + size]
        self.pos += size
        return chunk

    def u32(self, what: str, signed: bool = False) -> int:
        self.pos += (-(self.pos - 4)) % 4
        return struct.unpack(self.order + ("i" if signed else "I"), self._take(4, what))[0]

    def u8(self, what: str) -> int:
        return self._take(1, what)[0]

    def string(self, what: str) -> str:
        size = self.u32(what)
        text = self._take(size, what)
        if size == 0 or text[-1] != 0:
            raise MvposeError(f"{self.topic}: serialized {self.name} field '{what}' is not a NUL-terminated string")
        try:
            return text[:-1].decode()
        except UnicodeDecodeError as exc:
            raise MvposeError(f"{self.topic}: serialized {self.name} field '{what}' is not UTF-8") from exc


def parse_image(raw: bytes, topic: str) -> RawImage:
    """Header fields of a serialized Image, checked as ``convert.image_to_array`` checks a message.

    Raises MvposeError naming ``topic`` on truncated bytes, an unknown encoding or a size that
    disagrees with the data.
    """
    reader = _Reader(raw, topic)
    sec, nanosec = reader.u32("header.stamp.sec", signed=True), reader.u32("header.stamp.nanosec")
    frame_id = reader.string("header.frame_id")
    height, width = reader.u32("height"), reader.u32("width")
    encoding = reader.string("encoding")
    is_bigendian = reader.u8("is_bigendian")
    step, size = reader.u32("step"), reader.u32("data")
    available = len(raw) - reader.pos
    if size > available:
        raise MvposeError(f"{topic}: serialized Image announces {size} data bytes but holds {available}")
    check_image_layout(encoding, width, height, step, is_bigendian, size, topic)
    return RawImage(raw, sec * 1_000_000_000 + nanosec, frame_id, height, width, encoding, step)


def parse_compressed(raw: bytes, topic: str) -> RawCompressed:
    """Header fields and image size of a serialized CompressedImage, from the header bytes only.

    Raises MvposeError naming ``topic`` on truncated bytes, a format other than JPEG/PNG, or data
    that is not a JPEG/PNG with a readable size.
    """
    reader = _Reader(raw, topic, "CompressedImage")
    sec, nanosec = reader.u32("header.stamp.sec", signed=True), reader.u32("header.stamp.nanosec")
    frame_id = reader.string("header.frame_id")
    fmt = reader.string("format")
    size = reader.u32("data")
    available = len(raw) - reader.pos
    if size > available:
        raise MvposeError(f"{topic}: serialized CompressedImage announces {size} data bytes but holds {available}")
    check_format(fmt, topic)
    width, height = compressed_size(memoryview(raw)[reader.pos:reader.pos + size], topic)
    if width == 0 or height == 0:
        raise MvposeError(f"{topic}: compressed image has zero size ({width}x{height})")
    return RawCompressed(raw, sec * 1_000_000_000 + nanosec, frame_id, fmt, width, height)


def restamp(raw: bytes, stamp_ns: int) -> bytes:
    """A copy of serialized ``raw`` (first field a std_msgs/Header) with its stamp set to ``stamp_ns``."""
    order = _PLAIN_CDR.get(int.from_bytes(raw[:2], "big"), "<")
    stamp = struct.pack(order + "iI", stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
    return b"".join((raw[:4], stamp, memoryview(raw)[12:]))  # one copy of the pixels, not two
