"""Several 2D processes: set reports merged per stamp, reduced-size decoding mapped back to full-size pixels."""

from __future__ import annotations

import importlib.util
import json

import cv2
import numpy as np
import pytest

from mvpose_ros.errors import MvposeError
from mvpose_ros.io.image_codec import JPEG_FORMAT, decode_compressed, encode_jpeg
from mvpose_ros.ros.people_reports import ReportMerger, report_group
from mvpose_ros.ros.stamp_sets import StampAssembler

CAMS = ("cam_0", "cam_1", "cam_2", "cam_3")


def _report(stamp: int, cameras, group=None) -> str:
    return json.dumps({"stamp_ns": stamp, "cameras": list(cameras)} | ({"group": list(group)} if group else {}))


def test_a_set_goes_on_once_every_group_reported_with_the_union_of_cameras():
    merger = ReportMerger(CAMS)
    assert merger.add(_report(5, ["cam_1"], ["cam_1", "cam_3"]), "t") == []  # cam_3 left out by its node
    assert merger.add(_report(7, ["cam_0", "cam_2"], ["cam_0", "cam_2"]), "t") == []  # another set meanwhile
    (merged,) = merger.add(_report(5, ["cam_0", "cam_2"], ["cam_0", "cam_2"]), "t")
    assert (merged.stamp_ns, merged.cameras) == (5, ["cam_0", "cam_1", "cam_2"])  # people_node's camera order
    assert merger.stats() == {"merged": 1, "overflowed": 0, "pending": 1}


def test_a_report_without_group_is_whole_and_one_node_for_all_cameras_passes_at_once():
    merger = ReportMerger(CAMS)
    (plain,) = merger.add(_report(1, ["cam_0", "cam_3"]), "t")
    assert plain.cameras == ["cam_0", "cam_3"]
    (whole,) = merger.add(_report(2, CAMS, CAMS), "t")
    assert whole.cameras == list(CAMS)


def test_a_silent_node_costs_its_cameras_not_the_sets():
    merger = ReportMerger(CAMS, max_pending=3)
    out = [r for k in range(5) for r in merger.add(_report(k, ["cam_0", "cam_1"], ["cam_0", "cam_1"]), "t")]
    assert [(r.stamp_ns, r.cameras) for r in out] == [(0, ["cam_0", "cam_1"]), (1, ["cam_0", "cam_1"])]
    assert merger.stats() == {"merged": 2, "overflowed": 2, "pending": 3}


@pytest.mark.parametrize("data", ['{"stamp_ns": 1, "cameras": [], "group": "cam_0"}',
                                  '{"stamp_ns": 1, "cameras": [], "group": [3]}', "[1, 2]"])
def test_a_malformed_group_names_the_topic(data):
    with pytest.raises(MvposeError, match="/people_2d/sets"):
        ReportMerger(CAMS).add(data, "/people_2d/sets")
    assert report_group('{"stamp_ns": 1, "cameras": []}', "t") is None


def test_merged_reports_make_whole_sets_in_the_assembler():
    """Two 2D nodes' parts and reports, interleaved, give people_node one set with all four cameras."""
    assembler, merger = StampAssembler(CAMS, ("people",), timeout=10.0), ReportMerger(CAMS)
    out = []
    for cam in ("cam_0", "cam_2"):
        out += assembler.add(9, cam, "people", cam, 0.0)
    for report in merger.add(_report(9, ["cam_0", "cam_2"], ["cam_0", "cam_2"]), "t"):
        out += assembler.expect(report.stamp_ns, report.cameras, 0.0)
    assert out == []  # the other node's half is still on its way
    for cam in ("cam_1", "cam_3"):
        out += assembler.add(9, cam, "people", cam, 0.1)
    for report in merger.add(_report(9, ["cam_1", "cam_3"], ["cam_1", "cam_3"]), "t"):
        out += assembler.expect(report.stamp_ns, report.cameras, 0.1)
    (entry,) = out
    assert sorted(entry.cameras) == list(CAMS)


def test_reduced_jpeg_decode_maps_back_to_full_size_pixels():
    """A bright dot decoded at half and quarter size lands on its full-size pixel after ``full_size_pixels``."""
    from mvpose_ros.ros.nodes.people_2d_node import full_size_pixels

    image = np.zeros((96, 160, 3), np.uint8)
    cv2.circle(image, (101, 37), 5, (255, 255, 255), -1)
    data = encode_jpeg(image, 95)
    for r in (1, 2, 4):
        small = decode_compressed(data, JPEG_FORMAT, "t", reduction=r)
        assert small.shape == (96 // r, 160 // r, 3)
        grey = small[..., 0].astype(float)
        v, u = np.mgrid[:grey.shape[0], :grey.shape[1]]
        centre = np.array([(grey * u).sum(), (grey * v).sum()]) / grey.sum()
        np.testing.assert_allclose(full_size_pixels(centre, r), [101, 37], atol=0.35)
    with pytest.raises(MvposeError, match="reduction"):
        decode_compressed(data, JPEG_FORMAT, "t", reduction=3)


def test_a_camera_whose_image_fails_is_left_out_and_the_others_are_decoded_reduced():
    """people_2d_node (blazepose_multi, decode_reduction 2): a corrupt JPEG costs its camera, not the set."""
    pytest.importorskip("rclpy", reason="rclpy is not installed")
    pytest.importorskip("ai_edge_litert", reason="ai-edge-litert is not installed: pip install .[blazepose]")
    if importlib.util.find_spec("mediapipe") is None:
        pytest.skip("mediapipe (holds the .tflite models) is not installed: pip install .[blazepose]")
    import rclpy
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import CompressedImage

    from mvpose_ros.ros.nodes.people_2d_node import People2dNode
    from mvpose_ros.ros.set_views import SetView

    image = np.full((96, 160, 3), 90, np.uint8)
    good = CompressedImage(format=JPEG_FORMAT, data=encode_jpeg(image))
    bad = CompressedImage(format=JPEG_FORMAT, data=encode_jpeg(image)[:-40])  # cut short
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=97)
    node = People2dNode(context=context, parameter_overrides=[
        Parameter("source", value="blazepose_multi"), Parameter("decode_reduction", value=2),
        Parameter("cameras", value=["cam_0", "cam_1"])])
    try:
        views = [SetView(cam, None, None, None, {"image": msg}) for cam, msg in (("cam_0", bad), ("cam_1", good))]
        kept, images, reductions = node._decoded(views)
    finally:
        node.destroy_node()
        context.try_shutdown()
    assert [v.cam for v in kept] == ["cam_1"] and reductions == [2] and images[0].shape == (48, 80, 3)
    assert node.invalid == {"cam_0": 1, "cam_1": 0}
