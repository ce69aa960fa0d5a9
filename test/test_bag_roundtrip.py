"""Bags in the mvpose layout: write with BagWriter, read back bit-exact with BagReader and plain rosbags."""


import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import Reader

from mvpose_ros.core.geometry.camera import quaternion_to_rotation
from mvpose_ros.errors import MvposeError
from mvpose_ros.io import bag_schema as schema
from mvpose_ros.io.bag_reader import BagReader, read_rig
from mvpose_ros.io.bag_writer import BagWriter
from mvpose_ros.io.synthetic import resolve_rig

N_FRAMES = 4


@pytest.fixture(scope="module")
def rig():
    """The real H36M S9 rig shipped with the package, shrunk to small images."""
    return resolve_rig("h36m:S9").scaled(0.04)


def _content(rig, seed=0):
    rng = np.random.default_rng(seed)
    images = [[rng.integers(0, 256, (c.height, c.width, 3), dtype=np.uint8) for c in rig] for _ in range(N_FRAMES)]
    joints = rng.normal(size=(N_FRAMES, 17, 3))
    joints[1, 5] = np.nan
    uv = rng.uniform(0, 40, size=(N_FRAMES, len(rig), 17, 2))
    visible = rng.random(size=(N_FRAMES, len(rig), 17)) > 0.3
    stamps = [1_500_000_000_000_000_000 + k * 20_000_000 for k in range(N_FRAMES)]
    metas = [{"subject": "S9", "action": "walking", "subaction": 1 + (k >= 2), "fps": 50, "source": "test"}
             for k in range(N_FRAMES)]
    return images, joints, uv, visible, stamps, metas


def _write(path, rig, content, **kwargs):
    images, joints, uv, visible, stamps, metas = content
    kwargs.setdefault("image_format", "raw")  # bit-exact images (JPEG, the default: test_compressed_images)
    with BagWriter(path, rig, with_2d=True, **kwargs) as writer:
        for k in range(N_FRAMES):
            writer.write_frame(stamps[k], images[k], joints[k], uv[k], visible[k], metadata=metas[k])
    return path


@pytest.mark.parametrize("storage,compression", [
    ("sqlite3", "none"), ("sqlite3", "message"), ("sqlite3", "file"),
    ("mcap", "none"), ("mcap", "storage"), ("mcap", "message"),
])
def test_roundtrip_is_exact(tmp_path, rig, storage, compression):
    content = _content(rig)
    images, joints, uv, visible, stamps, metas = content
    bag = _write(tmp_path / "bag", rig, content, storage=storage, compression=compression)
    with BagReader(bag) as reader:
        assert reader.num_frames == N_FRAMES
        assert reader.rig.names == rig.names
        for got, want in zip(reader.rig, rig):
            np.testing.assert_array_equal(got.K, want.K)
            np.testing.assert_array_equal(got.R, want.R)
            np.testing.assert_array_equal(got.t, want.t)
            np.testing.assert_array_equal(got.dist, want.dist)
            assert (got.width, got.height, got.frame_id) == (want.width, want.height, want.frame_id)
        frames = list(reader.frames())
    assert [f.stamp_ns for f in frames] == stamps
    for k, frame in enumerate(frames):
        for v in range(len(rig)):
            np.testing.assert_array_equal(frame.images[v], images[k][v])
            assert frame.camera_infos[v]["k"] == rig[v].to_camera_info()["k"]
            assert frame.camera_infos[v]["frame_id"] == rig[v].frame_id
        np.testing.assert_array_equal(frame.joints_3d, joints[k])  # NaN joint stays NaN
        np.testing.assert_array_equal(frame.keypoints_2d, uv[k])
        np.testing.assert_array_equal(frame.visibility, visible[k].astype(float))
        assert frame.metadata == metas[k]


def test_metadata_written_only_when_it_changes_and_qos_recorded(tmp_path, rig):
    bag = _write(tmp_path / "bag", rig, _content(rig))
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert topics[schema.METADATA_TOPIC]["message_count"] == 2
    assert topics[schema.RIG_TOPIC]["message_count"] == 1
    assert topics[schema.TF_STATIC_TOPIC]["message_count"] == 1
    assert topics[schema.image_topic(3)]["message_count"] == N_FRAMES
    for name in (schema.TF_STATIC_TOPIC, schema.RIG_TOPIC):
        (qos,) = topics[name]["topic_metadata"]["offered_qos_profiles"]
        assert (qos["durability"], qos["reliability"], qos["depth"]) == ("transient_local", "reliable", 1)
    (qos,) = topics[schema.image_topic(0)]["topic_metadata"]["offered_qos_profiles"]
    assert (qos["durability"], qos["reliability"]) == ("volatile", "reliable")


def test_tf_static_places_every_optical_frame(tmp_path, rig):
    bag = _write(tmp_path / "bag", rig, _content(rig), storage="mcap")
    ts = schema.typestore()
    with Reader(bag) as reader:
        (conn,) = [c for c in reader.connections if c.topic == schema.TF_STATIC_TOPIC]
        ((_, stamp, raw),) = list(reader.messages([conn]))
        msg = ts.deserialize_cdr(raw, conn.msgtype)
        image_conn = next(c for c in reader.connections if c.topic == schema.image_topic(0))
        first_image_stamp = next(reader.messages([image_conn]))[1]
    assert stamp == first_image_stamp
    assert [tf.child_frame_id for tf in msg.transforms] == [c.frame_id for c in rig]
    point_world = np.array([0.3, -0.2, 1.1])
    for tf, camera in zip(msg.transforms, rig):
        assert tf.header.frame_id == "world"
        tr, q = tf.transform.translation, tf.transform.rotation
        R_cam_to_world = quaternion_to_rotation([q.x, q.y, q.z, q.w])
        # tf maps optical-frame coordinates into world: world = R p_cam + translation.
        p_cam = camera.world_to_camera(point_world)
        np.testing.assert_allclose(R_cam_to_world @ p_cam + [tr.x, tr.y, tr.z], point_world, atol=1e-9)


def test_read_rig_alone(tmp_path, rig):
    bag = _write(tmp_path / "bag", rig, _content(rig))
    assert read_rig(bag).names == rig.names


def test_writer_rejects_bad_input(tmp_path, rig):
    images, joints, *_ = _content(rig)
    with pytest.raises(MvposeError, match="storage 'zip'"):
        BagWriter(tmp_path / "a", rig, storage="zip")
    with pytest.raises(MvposeError, match="needs storage 'mcap'"):
        BagWriter(tmp_path / "a", rig, storage="sqlite3", compression="storage")
    (tmp_path / "exists").mkdir()
    with pytest.raises(MvposeError, match="exists already"):
        BagWriter(tmp_path / "exists", rig)
    with pytest.raises(MvposeError, match=f"camera '{rig[1].name}'"):
        with BagWriter(tmp_path / "b", rig) as writer:
            writer.write_frame(1, [images[0][0], images[0][0][:-1], *images[0][2:]])
    with pytest.raises(MvposeError, match="stamps must increase"):
        with BagWriter(tmp_path / "c", rig) as writer:
            writer.write_frame(5, images[0])
            writer.write_frame(5, images[1])
    with pytest.raises(MvposeError, match="2D ground truth"):
        with BagWriter(tmp_path / "d", rig, with_2d=False) as writer:
            writer.write_frame(5, images[0], keypoints_2d=np.zeros((len(rig), 17, 2)))


def test_messages_decode_with_ros_message_classes(tmp_path, rig):
    """The CDR bytes in the bag are what ROS 2 itself reads (rclpy's deserializer and message classes)."""
    serialization = pytest.importorskip("rclpy.serialization")
    from geometry_msgs.msg import PoseArray
    from sensor_msgs.msg import CameraInfo, Image
    from std_msgs.msg import String

    from mvpose_ros.ros.convert import camera_info_to_camera, image_to_array

    content = _content(rig)
    bag = _write(tmp_path / "bag", rig, content, storage="mcap")
    classes = {schema.IMAGE_TYPE: Image, schema.CAMERA_INFO_TYPE: CameraInfo, schema.POSE_ARRAY_TYPE: PoseArray,
               schema.STRING_TYPE: String}
    decoded = {}
    with Reader(bag) as reader:
        for conn, _, raw in reader.messages():
            if conn.msgtype in classes:
                decoded.setdefault(conn.topic, serialization.deserialize_message(bytes(raw), classes[conn.msgtype]))
    image = decoded[schema.image_topic(1)]
    assert image.encoding == "rgb8" and image.header.frame_id == rig[1].frame_id
    np.testing.assert_array_equal(image_to_array(image), content[0][0][1])
    camera = camera_info_to_camera(decoded[schema.camera_info_topic(2)], rig[2])
    np.testing.assert_array_equal(camera.K, rig[2].K)
    np.testing.assert_array_equal(camera.dist, rig[2].dist)
    gt = decoded[schema.GT_3D_TOPIC]
    assert gt.header.frame_id == "world" and len(gt.poses) == 17
    np.testing.assert_array_equal([[p.position.x, p.position.y, p.position.z] for p in gt.poses], content[1][0])
    assert "cameras:" in decoded[schema.RIG_TOPIC].data
