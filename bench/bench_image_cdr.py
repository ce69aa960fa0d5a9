"""What sync_node saves per camera image by forwarding CDR bytes instead of messages.

For one 1000x1002 rgb8 sensor_msgs/Image (the H36M S9 image size) in this process: the message
path (rclpy deserialize, then serialize again to publish) against the bytes path
(``image_cdr.parse_image`` to read and check the header, then ``restamp``). Medians of repeated
runs; the ratio is the number to quote, since the machine is noisy.

Run: ``.venv/bin/python bench/bench_image_cdr.py`` (a few seconds). Writes ``bench/results/image_cdr.json``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import write_result  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "image_cdr.json"
REPEATS = 60


def median_ms(fn) -> float:
    fn()
    times = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times) * 1e3)


def main() -> int:
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import Image

    from mvpose_ros.ros.convert import array_to_image
    from mvpose_ros.ros.image_cdr import parse_image, restamp

    pixels = np.random.default_rng(0).integers(0, 256, (1002, 1000, 3), dtype=np.uint8)
    raw = serialize_message(array_to_image(pixels, "rgb8", "cam_0_optical_frame"))
    results = {
        "deserialize_ms": median_ms(lambda: deserialize_message(raw, Image)),
        "serialize_ms": median_ms(lambda: serialize_message(deserialize_message(raw, Image))),
        "parse_and_restamp_ms": median_ms(lambda: restamp(parse_image(raw, "/cam_0/image_raw").raw, 5)),
        "copy_3mb_ms": median_ms(lambda: bytearray(raw)),
    }
    results["message_path_ms"] = results["serialize_ms"]  # deserialize + serialize, as the node would
    results["message_over_bytes_path"] = results["message_path_ms"] / results["parse_and_restamp_ms"]
    write_result(OUT, {"benchmark": "image_cdr", "image": "1000x1002 rgb8", "bytes": len(raw), "results": results})
    print(results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
