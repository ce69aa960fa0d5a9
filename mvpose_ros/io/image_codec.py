"""Compressed camera images as image_transport's ``compressed`` plugin writes them (JPEG or PNG, via cv2).

A ``sensor_msgs/CompressedImage`` holds the encoded bytes and a ``format`` such as
``"rgb8; jpeg compressed bgr8"`` (the original encoding, the codec, the encoding the codec saw).
JPEG stores colour, not a channel order: cv2 decodes to BGR, so every decode ends in RGB here
whatever the format names. ``compressed_size`` reads the width and height from the JPEG frame
header or the PNG IHDR chunk without decoding, so the sync node can check an image against its
CameraInfo from the header bytes alone.

Errors name the topic: bytes that are not a JPEG or PNG, a truncated JPEG (no end-of-image marker;
cv2 would hand back a half-grey image and only warn), a format another plugin wrote
(``compressedDepth``), or a decode that fails.
"""

from __future__ import annotations

import struct

import numpy as np

from mvpose_ros.errors import MvposeError

__all__ = ["JPEG_FORMAT", "DEFAULT_JPEG_QUALITY", "encode_jpeg", "decode_compressed", "compressed_size",
           "check_format"]

#: ``format`` of the JPEGs the converters write: rgb8 frames, encoded from BGR as the plugin does.
JPEG_FORMAT = "rgb8; jpeg compressed bgr8"
#: The converters' default JPEG quality (image_transport's is 80; 90 keeps detectors within a pixel).
DEFAULT_JPEG_QUALITY = 90

_JPEG_MAGIC = b"\xff\xd8"
_JPEG_END = b"\xff\xd9"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: JPEG start-of-frame markers (baseline, progressive, lossless, arithmetic): they carry the size.
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
#: Markers without a length field.
_STANDALONE = {0x01, *range(0xD0, 0xD8)}


def encode_jpeg(rgb: np.ndarray, quality: int = DEFAULT_JPEG_QUALITY) -> bytes:
    """(H, W, 3) uint8 RGB -> JPEG bytes at ``quality`` (1-100). Raises MvposeError for a bad quality."""
    if not 1 <= int(quality) <= 100:
        raise MvposeError(f"JPEG quality must be in [1, 100], got {quality}")
    import cv2  # here, not with the module: the header checks serve nodes that never decode (sync_node)

    bgr = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
    ok, data = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - cv2 fails only on arrays the checks above exclude
        raise MvposeError(f"cv2 could not JPEG-encode an image of shape {rgb.shape}")
    return data.tobytes()


def check_format(fmt: str, topic: str) -> None:
    """Raise MvposeError naming ``topic`` when ``fmt`` is a CompressedImage format this package cannot read."""
    text = fmt.lower()
    if "compresseddepth" in text or (text and not any(codec in text for codec in ("jpeg", "jpg", "png"))):
        raise MvposeError(f"{topic}: CompressedImage format '{fmt}' is not JPEG or PNG (image_transport's "
                          f"'compressed' plugin)")


def _codec(data: bytes | memoryview, topic: str) -> str:
    head = bytes(data[:8])
    if head.startswith(_JPEG_MAGIC):
        return "jpeg"
    if head == _PNG_MAGIC:
        return "png"
    raise MvposeError(f"{topic}: compressed image of {len(data)} bytes is neither JPEG nor PNG "
                      f"(starts {head.hex() or 'empty'})")


def _jpeg_size(data: bytes | memoryview, topic: str) -> tuple[int, int]:
    """(width, height) from the first start-of-frame segment; walks the segment headers only."""
    pos, size = 2, len(data)
    while pos + 4 <= size:
        if data[pos] != 0xFF:
            break
        marker = data[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker in _STANDALONE:
            pos += 2
            continue
        (length,) = struct.unpack(">H", bytes(data[pos + 2:pos + 4]))
        if marker in _SOF and pos + 9 <= size:
            height, width = struct.unpack(">HH", bytes(data[pos + 5:pos + 9]))
            return width, height
        if marker == 0xDA or length < 2:  # start of scan before any frame header: not a valid JPEG
            break
        pos += 2 + length
    raise MvposeError(f"{topic}: JPEG of {size} bytes has no readable frame header (corrupt or truncated)")


def compressed_size(data: bytes | memoryview, topic: str) -> tuple[int, int]:
    """(width, height) of JPEG or PNG bytes from their header. Raises MvposeError naming ``topic``."""
    if _codec(data, topic) == "png":
        if len(data) < 24:
            raise MvposeError(f"{topic}: PNG of {len(data)} bytes is truncated before its IHDR chunk")
        return struct.unpack(">II", bytes(data[16:24]))
    return _jpeg_size(data, topic)


#: ``decode_compressed``'s reductions -> cv2 flag names (a JPEG is decoded at that size by libjpeg's DCT scaling).
_REDUCED = {1: "IMREAD_COLOR", 2: "IMREAD_REDUCED_COLOR_2", 4: "IMREAD_REDUCED_COLOR_4", 8: "IMREAD_REDUCED_COLOR_8"}


def decode_compressed(data: bytes | memoryview | np.ndarray, fmt: str = "", topic: str = "image",
                      reduction: int = 1) -> np.ndarray:
    """JPEG or PNG bytes of a CompressedImage -> (H, W, 3) uint8 RGB.

    reduction : 1, 2, 4 or 8: decode at 1/reduction of the size (each side rounded up); a JPEG then costs
    about that much less to decode. Pixel u of the result covers full-size pixels reduction*u ..
    reduction*u + reduction - 1. Raises MvposeError naming ``topic`` for another format, bytes that are
    not JPEG/PNG, a JPEG cut short (no end-of-image marker) or one cv2 cannot decode.
    """
    if reduction not in _REDUCED:
        raise MvposeError(f"{topic}: decode reduction must be one of {sorted(_REDUCED)}, got {reduction!r}")
    check_format(fmt, topic)
    buffer = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data.reshape(-1)
    codec = _codec(memoryview(buffer), topic)
    if codec == "jpeg" and bytes(buffer[-2:]) != _JPEG_END:
        raise MvposeError(f"{topic}: JPEG of {buffer.size} bytes is truncated (no end-of-image marker)")
    import cv2

    bgr = cv2.imdecode(buffer, getattr(cv2, _REDUCED[reduction]))
    if bgr is None:
        raise MvposeError(f"{topic}: {codec.upper()} of {buffer.size} bytes cannot be decoded (corrupt data)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
