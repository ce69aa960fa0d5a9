"""Damaged bags: truncated or byte-flipped storage files and bad metadata raise MvposeError naming the bag."""

import re
import shutil

import numpy as np
import pytest

from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.bag_reader import BagReader
from mvpose_ros.io.bag_writer import BagWriter


def _rig() -> CameraRig:
    """Two small real-format cameras looking at the origin from 3 m (front and side)."""
    K = [[50.0, 0, 16], [0, 50.0, 12], [0, 0, 1]]
    front = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # looks along +y, z up
    side = np.array([[0.0, 1, 0], [0, 0, -1], [-1, 0, 0]])  # looks along -x
    return CameraRig((
        Camera(K=K, R=front, t=[0, 0, 3.0], width=32, height=24, name="front"),
        Camera(K=K, R=side, t=[0, 0, 3.0], width=32, height=24, name="side"),
    ))


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    """One clean bag per storage/compression, written once; tests copy them."""
    rig = _rig()
    rng = np.random.default_rng(1)
    made = {}
    for storage, compression in [("sqlite3", "none"), ("mcap", "none"), ("mcap", "storage"), ("sqlite3", "file")]:
        path = tmp_path_factory.mktemp("bags") / f"{storage}_{compression}"
        with BagWriter(path, rig, storage=storage, compression=compression, image_format="raw") as writer:
            for k in range(6):
                images = [rng.integers(0, 256, (24, 32, 3), dtype=np.uint8) for _ in rig]
                writer.write_frame(10**9 + k * 10**7, images, rng.normal(size=(17, 3)), metadata={"k": k // 3})
        made[(storage, compression)] = path
    return made


def _copy(bags, key, tmp_path):
    target = tmp_path / "bag"
    shutil.copytree(bags[key], target)
    storage_file = next(p for p in target.iterdir() if p.name != "metadata.yaml")
    return target, storage_file


def _read_all(path):
    with BagReader(path) as reader:
        return list(reader.frames())


def test_clean_bags_read(bags):
    for path in bags.values():
        assert len(_read_all(path)) == 6


@pytest.mark.parametrize("key", [("sqlite3", "none"), ("mcap", "none"), ("mcap", "storage"), ("sqlite3", "file")])
@pytest.mark.parametrize("fraction", [0.3, 0.8])
def test_truncated_storage_file(bags, tmp_path, key, fraction):
    bag, storage_file = _copy(bags, key, tmp_path)
    data = storage_file.read_bytes()
    storage_file.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(MvposeError, match=re.escape(f"bag '{bag}'") + ".*(corrupt|truncated)"):
        _read_all(bag)


@pytest.mark.parametrize("key", [("sqlite3", "none"), ("mcap", "none"), ("mcap", "storage"), ("sqlite3", "file")])
def test_flipped_header_bytes(bags, tmp_path, key):
    bag, storage_file = _copy(bags, key, tmp_path)
    data = bytearray(storage_file.read_bytes())
    data[:8] = bytes(b ^ 0xFF for b in data[:8])  # file magic (sqlite header, mcap magic, zstd frame magic)
    storage_file.write_bytes(bytes(data))
    with pytest.raises(MvposeError, match=re.escape(f"bag '{bag}' is corrupt")):
        _read_all(bag)


@pytest.mark.parametrize("key", [("sqlite3", "none"), ("mcap", "none")])
def test_flipped_message_lengths(bags, tmp_path, key):
    """Flip the bytes of an image message's CDR sequence length, wherever that message lies in the file."""
    bag, storage_file = _copy(bags, key, tmp_path)
    data = bytearray(storage_file.read_bytes())
    # Image CDR: ... encoding "rgb8\0", is_bigendian, step (uint32 = 96), then the data length (uint32 = 2304).
    marker = (2304).to_bytes(4, "little")
    offset = data.index(marker)
    data[offset:offset + 4] = bytes(b ^ 0xFF for b in data[offset:offset + 4])
    storage_file.write_bytes(bytes(data))
    with pytest.raises(MvposeError, match=re.escape(f"bag '{bag}'")):
        _read_all(bag)


def test_bad_metadata_yaml_and_missing_storage(bags, tmp_path):
    bag, storage_file = _copy(bags, ("sqlite3", "none"), tmp_path)
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    with pytest.raises(MvposeError, match="metadata.yaml"):
        _read_all(bag)
    shutil.copy(bags[("sqlite3", "none")] / "metadata.yaml", bag / "metadata.yaml")
    storage_file.unlink()
    with pytest.raises(MvposeError, match="missing"):
        _read_all(bag)
    with pytest.raises(MvposeError, match="does not exist"):
        _read_all(tmp_path / "nothing")


def test_count_mismatch_reported_as_truncation(bags, tmp_path):
    bag, _ = _copy(bags, ("mcap", "none"), tmp_path)
    meta = bag / "metadata.yaml"
    text = meta.read_text()
    # Claim one more image on camera 0 than the storage holds (as a bag cut short after its metadata was written).
    head, tail = text.split("name: /cam_0/image_raw", 1)
    head_lines = head.rsplit("message_count: 6", 1)
    assert len(head_lines) == 2, "layout of metadata.yaml changed"
    meta.write_text(head_lines[0] + "message_count: 7" + head_lines[1] + "name: /cam_0/image_raw" + tail)
    with pytest.raises(MvposeError, match="truncated: /cam_0/image_raw holds 6 messages but metadata.yaml lists 7"):
        _read_all(bag)


def test_bag_without_rig_topic(tmp_path):
    from rosbags.rosbag2 import Writer

    from mvpose_ros.io import bag_schema as schema

    path = tmp_path / "foreign"
    with Writer(path, version=9) as writer:
        writer.add_connection("/chatter", schema.STRING_TYPE, typestore=schema.typestore())
    with pytest.raises(MvposeError, match="no topic /rig/calibration"):
        _read_all(path)
