"""set_views: which cameras of an assembled set a stage can use, and why the others are left out."""

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

from mvpose_ros.core.calibration import load_shipped_rig  # noqa: E402
from mvpose_ros.core.heatmaps.grid import heatmap_camera, render_ground_truth  # noqa: E402
from mvpose_ros.io.synthetic import load_motion  # noqa: E402
from mvpose_ros.ros.camera_cache import CameraCache  # noqa: E402
from mvpose_ros.ros.convert import camera_info_to_camera, camera_to_camera_info  # noqa: E402
from mvpose_ros.ros.heatmap_msgs import heatmaps_to_image, image_to_heatmaps  # noqa: E402
from mvpose_ros.ros.rig_source import RigSource  # noqa: E402
from mvpose_ros.ros.set_views import set_views, view_drop_reason  # noqa: E402
from mvpose_ros.ros.stamp_sets import StampSet  # noqa: E402
from mvpose_ros.ros.sync import ns_to_stamp  # noqa: E402

CAMS = ("cam_0", "cam_1", "cam_2", "cam_3")
INFO = {cam: f"/{cam}/heatmaps/camera_info" for cam in CAMS}
MAPS = {cam: f"/{cam}/heatmaps" for cam in CAMS}


@pytest.fixture(scope="module")
def heatmap_set():
    """A set of the real S9 rig's 64x48 heatmap grids: per camera the maps Image and grid CameraInfo."""
    rig = load_shipped_rig("h36m_S9")
    grids = [heatmap_camera(c, 64, 48) for c in rig]
    maps = render_ground_truth(load_motion().joints[0], grids, 2.0)
    stamp = ns_to_stamp(10)
    parts = {cam: {"maps": heatmaps_to_image(m, g.frame_id, stamp), "info": camera_to_camera_info(g, stamp)}
             for cam, g, m in zip(CAMS, grids, maps)}
    return rig, grids, maps, parts


def heatmaps(cam, parts):
    info = parts["info"]
    return image_to_heatmaps(parts["maps"], MAPS[cam], 17, (info.width, info.height))


def test_every_whole_camera_placed_by_the_rig_is_a_view_in_camera_order(heatmap_set):
    rig, grids, maps, parts = heatmap_set
    derived = []
    cache = CameraCache(lambda camera: derived.append(camera.name) or camera.width)
    entry = StampSet(10, 0.0, cameras={cam: parts[cam] for cam in reversed(CAMS)})
    source = RigSource(None, "h36m_S9")  # a rig file: no node needed
    views, left_out = set_views(entry, CAMS, ("maps", "info"), source, cache, INFO, heatmaps)
    assert left_out == {} and [v.cam for v in views] == list(CAMS) and len(derived) == 4
    for view, grid, expected in zip(views, grids, maps):
        np.testing.assert_allclose(view.camera.K, camera_info_to_camera(parts[view.cam]["info"], grid).K)
        np.testing.assert_allclose(view.camera.R, grid.R)
        assert view.derived == 64 and view.parts is entry.cameras[view.cam]
        np.testing.assert_allclose(view.value, expected, atol=1e-6)
    again, _ = set_views(entry, CAMS, ("maps", "info"), source, cache, INFO, heatmaps)
    assert len(derived) == 4 and all(a.camera is b.camera for a, b in zip(again, views))  # the cache held
    set_views(entry, CAMS, ("maps", "info"), RigSource(None, "h36m_S9"), cache, INFO, heatmaps)
    assert len(derived) == 8  # a new rig (new poses): every camera rebuilt


def test_cameras_left_out_say_why_and_an_unfinished_camera_is_no_view(heatmap_set):
    _, _, _, parts = heatmap_set
    unknown = camera_to_camera_info(heatmap_camera(load_shipped_rig("h36m_S9")[1], 64, 48))
    unknown.header.frame_id = "nobody_optical"
    corrupt = heatmaps_to_image(np.full((17, 48, 64), np.nan, np.float32), "x", ns_to_stamp(10))
    entry = StampSet(10, 0.0, cameras={"cam_0": parts["cam_0"],
                                       "cam_1": {"maps": parts["cam_1"]["maps"], "info": unknown},
                                       "cam_2": {"maps": corrupt, "info": parts["cam_2"]["info"]},
                                       "cam_3": {"info": parts["cam_3"]["info"]}})
    views, left_out = set_views(entry, CAMS, ("maps", "info"), RigSource(None, "h36m_S9"), CameraCache(), INFO,
                                heatmaps)
    assert [v.cam for v in views] == ["cam_0"] and sorted(left_out) == ["cam_1", "cam_2"]
    assert str(left_out["cam_1"]) == "/cam_1/heatmaps/camera_info: no rig camera has frame_id 'nobody_optical'"
    assert "/cam_2/heatmaps" in str(left_out["cam_2"]) and "NaN" in str(left_out["cam_2"])
    info_only, _ = set_views(entry, CAMS, ("info",), RigSource(None, "h36m_S9"), CameraCache(), INFO)
    assert [v.cam for v in info_only] == ["cam_0", "cam_2", "cam_3"] and info_only[0].value is None


def test_a_bad_camera_info_is_left_out_naming_its_topic(heatmap_set):
    _, _, _, parts = heatmap_set
    bad = camera_to_camera_info(heatmap_camera(load_shipped_rig("h36m_S9")[0], 64, 48))
    bad.k = [0.0] * 9
    entry = StampSet(10, 0.0, cameras={"cam_0": {"info": bad}, "cam_1": parts["cam_1"]})
    views, left_out = set_views(entry, CAMS, ("info",), RigSource(None, "h36m_S9"), CameraCache(), INFO)
    assert [v.cam for v in views] == ["cam_1"] and "/cam_0/heatmaps/camera_info" in str(left_out["cam_0"])


def test_view_drop_reason():
    assert view_drop_reason([(17, 48, 64)] * 2, 2) is None
    assert view_drop_reason([(17, 48, 64)], 2) == "too_few_views"
    assert view_drop_reason([], 1) == "too_few_views"
    assert view_drop_reason([(17, 48, 64), (17, 64, 64)], 2) == "grid_sizes_differ"
