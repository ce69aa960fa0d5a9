"""JPEG CompressedImage bags: the codec, the writer's default, BagReader, the CDR header reader and the CLI."""

import struct
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import Reader, Writer

from mvpose_ros.cli import main
from mvpose_ros.errors import MvposeError
from mvpose_ros.io import bag_schema as schema
from mvpose_ros.io.bag_reader import BagReader
from mvpose_ros.io.bag_writer import BagWriter
from mvpose_ros.io.image_codec import JPEG_FORMAT, compressed_size, decode_compressed, encode_jpeg
from mvpose_ros.io.render import render_view
from mvpose_ros.io.synthetic import SyntheticScene, load_motion, resolve_rig, write_synthetic_bag

POSE2SIM = Path(__file__).resolve().parents[2] / "shared" / "data" / "video" / "pose2sim_single"


@pytest.fixture(scope="module")
def rig():
    return resolve_rig("h36m:S9").scaled(0.1)


@pytest.fixture(scope="module")
def rendered(rig):
    return [render_view(cam, load_motion().joints[0]) for cam in rig]


def test_jpeg_roundtrip_is_close_and_sizes_come_from_the_header(rendered):
    image = rendered[0]
    data = encode_jpeg(image, 90)
    assert data[:2] == b"\xff\xd8" and compressed_size(data, "t") == (image.shape[1], image.shape[0])
    back = decode_compressed(data, JPEG_FORMAT, "t")
    assert back.shape == image.shape and back.dtype == np.uint8
    assert np.abs(back.astype(int) - image).mean() < 3.0  # sharp lines on 100 px images
    # colour order: a pure red image stays red (JPEG stores colour; cv2 decodes BGR, we hand back RGB)
    red = np.zeros((16, 16, 3), np.uint8)
    red[..., 0] = 255
    assert decode_compressed(encode_jpeg(red), JPEG_FORMAT)[8, 8].argmax() == 0
    assert len(encode_jpeg(image, 50)) < len(data) < len(encode_jpeg(image, 98))
    ok, png = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    assert compressed_size(png.tobytes(), "t") == (image.shape[1], image.shape[0])
    np.testing.assert_array_equal(decode_compressed(png.tobytes(), "rgb8; png compressed bgr8", "t"), image)


@pytest.mark.parametrize("mutate, fmt, message", [
    (lambda d: d[: len(d) // 2], JPEG_FORMAT, "/cam_1/image_raw/compressed: JPEG of .* is truncated"),
    (lambda d: b"GIF89a" + d[6:], JPEG_FORMAT, "/cam_1/image_raw/compressed: compressed image .* neither JPEG nor PNG"),
    (lambda d: b"", JPEG_FORMAT, "neither JPEG nor PNG .*empty"),
    (lambda d: d, "16UC1; compressedDepth", "format '16UC1; compressedDepth' is not JPEG or PNG"),
    (lambda d: d[:2] + b"\x00" * (len(d) - 4) + d[-2:], JPEG_FORMAT, "cannot be decoded|no readable frame header"),
])
def test_bad_compressed_images_name_the_topic(rendered, mutate, fmt, message):
    data = mutate(encode_jpeg(rendered[0]))
    with pytest.raises(MvposeError, match=message):
        if "frame header" in message:
            compressed_size(data, "/cam_1/image_raw/compressed")
        decode_compressed(data, fmt, "/cam_1/image_raw/compressed")


def test_random_damage_gives_clean_errors_or_an_image(rendered):
    """Flipped bytes anywhere in a JPEG: decoding gives an RGB image of the right size or an MvposeError."""
    data = bytearray(encode_jpeg(rendered[1]))
    rng = np.random.default_rng(4)
    outcomes = {"image": 0, "error": 0}
    for _ in range(150):
        damaged = bytearray(data)
        for pos in rng.integers(0, len(damaged), rng.integers(1, 8)):
            damaged[pos] = int(rng.integers(0, 256))
        if rng.random() < 0.3:
            damaged = damaged[: int(rng.integers(0, len(damaged)))]
        try:
            size = compressed_size(bytes(damaged), "t")
            image = decode_compressed(bytes(damaged), JPEG_FORMAT, "t")
        except MvposeError as exc:
            assert str(exc).startswith("t: ")
            outcomes["error"] += 1
            continue
        assert image.dtype == np.uint8 and image.ndim == 3 and (image.shape[1], image.shape[0]) == size
        outcomes["image"] += 1
    assert outcomes["error"] > 10 and outcomes["image"] > 10, outcomes


def _scene_bag(tmp_path, rig, name="bag", **kwargs):
    scene = SyntheticScene(rig, load_motion())
    write_synthetic_bag(tmp_path / name, scene, num_frames=3, stride=9, **kwargs)
    return tmp_path / name, scene


def test_converters_write_jpeg_by_default_and_readers_decode_it(tmp_path, rig):
    bag, scene = _scene_bag(tmp_path, rig, storage="mcap")
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    topics = {t["topic_metadata"]["name"]: t["topic_metadata"]["type"] for t in info["topics_with_message_count"]}
    for i in range(len(rig)):
        assert topics[schema.compressed_image_topic(i)] == "sensor_msgs/msg/CompressedImage"
        assert schema.image_topic(i) not in topics
    with Reader(bag) as reader:
        conn = next(c for c in reader.connections if c.topic == "/cam_2/image_raw/compressed")
        msg = schema.typestore().deserialize_cdr(next(reader.messages([conn]))[2], conn.msgtype)
    assert msg.format == JPEG_FORMAT and msg.header.frame_id == rig[2].frame_id and bytes(msg.data[:2]) == b"\xff\xd8"
    joints = scene.ground_truth(np.array([0, 9, 18]))[0]
    with BagReader(bag) as reader:
        assert reader.num_frames == 3 and reader.image_topics[0] == "/cam_0/image_raw/compressed"
        frames = list(reader.frames())
        bare = list(reader.frames(images=False))
    for k, frame in enumerate(frames):
        want = scene.render(joints[k])
        for v in range(len(rig)):
            assert frame.images[v].shape == want[v].shape
            assert np.abs(frame.images[v].astype(int) - want[v]).mean() < 3.0
    assert [f.stamp_ns for f in bare] == [f.stamp_ns for f in frames] and all(f.images == () for f in bare)
    np.testing.assert_array_equal(bare[1].joints_3d, frames[1].joints_3d)


def test_raw_is_still_written_on_request_and_is_exact(tmp_path, rig):
    bag, scene = _scene_bag(tmp_path, rig, image_format="raw")
    with BagReader(bag) as reader:
        assert reader.image_topics == [schema.image_topic(i) for i in range(len(rig))]
        first = next(reader.frames())
    np.testing.assert_array_equal(first.images[1], scene.render(scene.motion.joints[0])[1])
    with pytest.raises(MvposeError, match="image format 'png' is not supported"):
        BagWriter(tmp_path / "x", rig, image_format="png")
    with pytest.raises(MvposeError, match=r"JPEG quality must be in \[1, 100\], got 0"):
        BagWriter(tmp_path / "y", rig, jpeg_quality=0)


def _rewrite(src, dst, change):
    """Copy bag ``src`` to ``dst`` with rosbags, passing each (topic, k-th message of it, raw) through ``change``."""
    seen: dict[str, int] = {}
    with Reader(src) as reader, Writer(dst, version=Writer.VERSION_LATEST) as writer:
        conns = {c.id: writer.add_connection(c.topic, c.msgtype, typestore=schema.typestore(),
                                             offered_qos_profiles=c.ext.offered_qos_profiles)
                 for c in reader.connections}
        for conn, stamp, raw in reader.messages():
            k = seen[conn.topic] = seen.get(conn.topic, -1) + 1
            writer.write(conns[conn.id], stamp, change(conn.topic, k, bytes(raw)))


def corrupt_jpeg(raw: bytes) -> bytes:
    """A serialized CompressedImage whose JPEG is cut short (the CDR stays well formed)."""
    msg = schema.typestore().deserialize_cdr(raw, schema.COMPRESSED_IMAGE_TYPE)
    msg.data = msg.data[: len(msg.data) // 3]
    return schema.typestore().serialize_cdr(msg, schema.COMPRESSED_IMAGE_TYPE)


def test_a_corrupt_jpeg_in_a_bag_is_named(tmp_path, rig):
    """A JPEG cut short (its header fine) raises, naming the topic, where its pixels are used; one that is no
    JPEG at all is refused as its frame is read. Images are decoded on first access only."""
    bag, _ = _scene_bag(tmp_path, rig)

    def not_jpeg(raw):
        msg = schema.typestore().deserialize_cdr(raw, schema.COMPRESSED_IMAGE_TYPE)
        msg.data = np.frombuffer(b"GIF89a" + bytes(msg.data[6:]), dtype=np.uint8)
        return schema.typestore().serialize_cdr(msg, schema.COMPRESSED_IMAGE_TYPE)

    bad = {("/cam_3/image_raw/compressed", 1): corrupt_jpeg, ("/cam_0/image_raw/compressed", 2): not_jpeg}
    _rewrite(bag, tmp_path / "bad", lambda t, k, raw: bad[(t, k)](raw) if (t, k) in bad else raw)
    with BagReader(tmp_path / "bad") as reader:
        frames = reader.frames()
        first = next(frames)
        assert repr(first.images) == "LazyImages(4 images, 0 decoded)"
        assert first.images[1].shape == (rig[1].height, rig[1].width, 3)
        assert repr(first.images) == "LazyImages(4 images, 1 decoded)" and first.images[1] is first.images[1]
        assert len(first.images[:2]) == 2 and len(list(first.images)) == 4
        second = next(frames)
        assert second.images[2].shape == (rig[2].height, rig[2].width, 3)  # the others of its frame still read
        with pytest.raises(MvposeError, match=r"bag '.*bad' topic /cam_3/image_raw/compressed: JPEG of \d+ bytes is "
                                              r"truncated"):
            second.images[3]
        with pytest.raises(MvposeError, match=r"bag '.*bad' topic /cam_0/image_raw/compressed: compressed image of "
                                              r"\d+ bytes is neither JPEG nor PNG"):
            next(frames)
        # the small topics alone still read
        assert len(list(reader.frames(images=False))) == 3


def test_a_bag_with_both_transports_reads_raw(tmp_path, rig):
    raw_bag, scene = _scene_bag(tmp_path, rig, "raw", image_format="raw")
    jpeg_bag, _ = _scene_bag(tmp_path, rig, "jpeg")
    both = tmp_path / "both"
    with Reader(raw_bag) as a, Reader(jpeg_bag) as b, Writer(both, version=Writer.VERSION_LATEST) as writer:
        conns = {}
        for reader in (a, b):
            for c in reader.connections:
                if c.topic not in conns:
                    conns[c.topic] = writer.add_connection(c.topic, c.msgtype, typestore=schema.typestore(),
                                                           offered_qos_profiles=c.ext.offered_qos_profiles)
        rows = [(stamp, c.topic, bytes(raw)) for reader in (a, b) for c, stamp, raw in reader.messages()
                if reader is a or c.topic.endswith("/compressed")]
        for stamp, topic, raw in sorted(rows, key=lambda r: r[0]):
            writer.write(conns[topic], stamp, raw)
    with BagReader(both) as reader:
        assert reader.image_topics[0] == "/cam_0/image_raw"
        np.testing.assert_array_equal(next(reader.frames()).images[0], scene.render(scene.motion.joints[0])[0])


def test_compressed_cdr_header_matches_rclpy_and_restamps(rendered):
    serialization = pytest.importorskip("rclpy.serialization")
    from sensor_msgs.msg import CompressedImage

    from mvpose_ros.ros.image_cdr import parse_compressed, restamp
    from mvpose_ros.ros.sync import ns_to_stamp

    data = encode_jpeg(rendered[0])
    for frame_id in ("", "a", "ab", "abc", "cam_0_optical_frame"):
        msg = CompressedImage(format=JPEG_FORMAT, data=data)
        msg.header.frame_id, msg.header.stamp = frame_id, ns_to_stamp(12_345_678_901)
        raw = serialization.serialize_message(msg)
        got = parse_compressed(raw, "/cam_0/image_raw/compressed")
        assert (got.stamp_ns, got.frame_id, got.format) == (12_345_678_901, frame_id, JPEG_FORMAT)
        assert (got.width, got.height) == (rendered[0].shape[1], rendered[0].shape[0]) and got.compressed
        back = serialization.deserialize_message(restamp(raw, 7_000_000_003), CompressedImage)
        assert (back.header.stamp.sec, back.header.stamp.nanosec) == (7, 3) and back.header.frame_id == frame_id
        assert bytes(back.data) == data and back.format == JPEG_FORMAT
    raw = serialization.serialize_message(CompressedImage(format=JPEG_FORMAT, data=data))
    with pytest.raises(MvposeError, match="/t: serialized CompressedImage is truncated in field 'data'"):
        parse_compressed(raw[:54], "/t")
    with pytest.raises(MvposeError, match="/t: serialized CompressedImage announces"):
        parse_compressed(raw[:-100], "/t")
    bad = CompressedImage(format=JPEG_FORMAT, data=b"\x89PNX" + data[4:])
    with pytest.raises(MvposeError, match="/t: compressed image of .* neither JPEG nor PNG"):
        parse_compressed(serialization.serialize_message(bad), "/t")
    depth = CompressedImage(format="32FC1; compressedDepth png", data=data)
    with pytest.raises(MvposeError, match="compressedDepth png' is not JPEG or PNG"):
        parse_compressed(serialization.serialize_message(depth), "/t")
    with pytest.raises(MvposeError, match=r"/t: serialized CompressedImage has unsupported CDR encapsulation"):
        parse_compressed(b"\x00\x0a\x00\x00" + raw[4:], "/t")
    assert struct.unpack("<i", restamp(raw, 2_000_000_000)[4:8])[0] == 2


def test_cli_image_options(tmp_path, capsys):
    args = ["convert", "synthetic", "--frames", "2", "--scale", "0.1", "--quiet"]
    assert main(args + ["--out", str(tmp_path / "q40"), "--jpeg-quality", "40"]) == 0
    assert main(args + ["--out", str(tmp_path / "q95"), "--jpeg-quality", "95"]) == 0
    assert main(args + ["--out", str(tmp_path / "raw"), "--raw-images"]) == 0

    def size(name):
        return sum(p.stat().st_size for p in (tmp_path / name).iterdir())

    assert size("q40") < size("q95") < size("raw")
    with BagReader(tmp_path / "raw") as reader:
        assert reader.image_topics[0] == "/cam_0/image_raw"
    with pytest.raises(SystemExit):
        main(args + ["--out", str(tmp_path / "bad"), "--jpeg-quality", "101"])
    assert "must be in [1, 100], got 101" in capsys.readouterr().err


def test_real_clip_fits_the_size_target(tmp_path):
    """The shared 1080x1920 4-camera clip: 3 frames as JPEG (default) against raw: size per frame and pixels."""
    calibration = POSE2SIM / "Calib.qca.txt"
    if not calibration.is_file():
        pytest.skip(f"real clip {POSE2SIM} is absent")
    videos = [str(POSE2SIM / f"cam0{i}.mp4") for i in range(1, 5)]
    for name, extra in (("jpeg", []), ("raw", ["--raw-images"])):
        assert main(["convert", "video", "--calibration", str(calibration), "--videos", *videos, "--out",
                     str(tmp_path / name), "--max-frames", "3", "--quiet", *extra]) == 0
    sizes = {name: sum(p.stat().st_size for p in (tmp_path / name).iterdir()) for name in ("jpeg", "raw")}
    assert sizes["jpeg"] / 3 < 2.5e6  # per frame: 100 frames <= 250 MB (raw: ~25 MB per frame)
    assert sizes["raw"] > 10 * sizes["jpeg"]
    with BagReader(tmp_path / "jpeg") as jpeg, BagReader(tmp_path / "raw") as raw:
        for a, b in zip(jpeg.frames(), raw.frames()):
            for x, y in zip(a.images, b.images):
                assert x.shape == y.shape and np.abs(x.astype(int) - y).mean() < 1.5


def test_graph_finds_the_cameras_and_frame_topic_of_either_transport():
    pytest.importorskip("rclpy")
    from mvpose_ros.ros.bag_play import camera_image_topic
    from mvpose_ros.ros.graph import bag_cameras, output_topics

    jpeg = {"/cam_1/image_raw/compressed", "/cam_0/image_raw/compressed", "/cam_10/image_raw/compressed", "/x"}
    assert bag_cameras(jpeg) == ["cam_0", "cam_1", "cam_10"]
    assert bag_cameras(jpeg | {"/cam_0/image_raw"}) == ["cam_0", "cam_1", "cam_10"]
    assert camera_image_topic(jpeg) == "/cam_0/image_raw/compressed"
    assert camera_image_topic(jpeg | {"/cam_0/image_raw"}) == "/cam_0/image_raw"
    assert camera_image_topic({"/cam_1/image_raw"}, "cam_1") == "/cam_1/image_raw"
    recorded = {t for t, _, _ in output_topics(["cam_0"], images=False)}
    assert "/cam_0/heatmaps" in recorded and not {t for t in recorded if "image_raw" in t}
    assert {"/cam_0/sync/image_raw", "/cam_0/sync/image_raw/compressed"} <= {t for t, _, _ in output_topics(["cam_0"])}


def test_a_jpeg_whose_size_disagrees_with_its_camera_info_leaves_the_set(rendered):
    """sync_node's size check reads a CompressedImage's size from its JPEG header, as a raw Image's from its fields."""
    serialization = pytest.importorskip("rclpy.serialization")
    from sensor_msgs.msg import CameraInfo, CompressedImage

    from mvpose_ros.ros.image_cdr import parse_compressed
    from mvpose_ros.ros.sync import SyncSet, without_size_mismatches

    h, w = rendered[0].shape[:2]
    raw = serialization.serialize_message(CompressedImage(format=JPEG_FORMAT, data=encode_jpeg(rendered[0])))
    image = parse_compressed(raw, "/cam_0/image_raw/compressed")
    good, wrong = CameraInfo(width=w, height=h), CameraInfo(width=w // 2, height=h // 2)
    kept, left_out = without_size_mismatches(SyncSet(5, (5, 6), ((image, good), (image, wrong))), ("cam_0", "cam_1"))
    assert kept.stamps_ns == (5, None) and list(left_out) == ["cam_1"]
    assert left_out["cam_1"] == f"image is {w}x{h} but its camera_info says {w // 2}x{h // 2}"
