"""Parameters of the graph's nodes (fusion_node, rpsm_node, replay_node, eval_node): one ParamSpec each.

Descriptions and ranges reach ``ros2 param describe``; defaults match ``config/graph.yaml``.
"""

from __future__ import annotations

from mvpose_ros.core.cpu_threads import DEFAULT_TORCH_THREADS
from mvpose_ros.core.heatmaps.corruption import CORRUPTION_PRESETS
from mvpose_ros.core.heatmaps.maps import SUBPIXEL_METHODS
from mvpose_ros.core.heatmaps.views import OUTSIDE_POLICIES
from mvpose_ros.core.pose3d import compiled
from mvpose_ros.core.pose3d.estimate import POSE_METHODS
from mvpose_ros.core.pose3d.pictorial import INTERPOLATIONS, RpsmConfig
from mvpose_ros.ros.params import ParamSpec
from mvpose_ros.stages.source_choices import EPIPOLAR_REDUCTIONS, HEATMAP_SOURCES, NETWORK_CROPS, NETWORK_FUSIONS

__all__ = ["CAMERAS_PARAM", "RIG_PARAM", "TORCH_THREADS_PARAM", "FUSION_PARAMS", "RPSM_PARAMS", "REPLAY_PARAMS",
           "EVAL_PARAMS", "rpsm_config", "node_rpsm_config"]

_DEFAULT = RpsmConfig()
CAMERAS_PARAM = ParamSpec("cameras", "str_list", ["cam_0", "cam_1", "cam_2", "cam_3"],
                          "camera namespaces of the rig, in view order", min_items=1)
RIG_PARAM = ParamSpec("rig_file", "str", "",
                      "rig file (any supported calibration format) or shipped rig name (e.g. h36m_S9); empty: "
                      "the latched /rig/calibration topic (a bag's rig YAML). Cameras match by CameraInfo frame_id")
TORCH_THREADS_PARAM = ParamSpec("torch_threads", "int", DEFAULT_TORCH_THREADS,
                                "CPU threads of torch's operators in this process (network, epipolar fusion, PSM "
                                "sampling); 1: no OpenMP workers spin-waiting for cores other processes hold "
                                "(bench/results/torch_threads.json)", 1, 256)
_SET_PARAMS = (
    ParamSpec("set_timeout", "float", 0.5, "an unfinished set is flushed after this long (s)", 0.001, 60.0),
    ParamSpec("camera_timeout", "float", 1.0, "a camera silent this long is 'degraded' and not waited for (s)",
              0.001, 3600.0),
    ParamSpec("status_period", "float", 1.0, "period of the JSON status topic (s)", 0.01, 3600.0),
)

FUSION_PARAMS = (
    CAMERAS_PARAM, RIG_PARAM,
    ParamSpec("source", "str", "ground_truth", "heatmap source (ground_truth: Gaussians at the projected "
              "/human_pose_3d/ground_truth of the same stamp; network: a core.fusion checkpoint; blazepose: "
              "MediaPipe BlazePose on each image, needs pip install .[blazepose])", choices=HEATMAP_SOURCES),
    ParamSpec("corruption", "str", "none", "ground_truth source: seeded detector-like corruption of the heatmaps "
              "(core.heatmap_corruption preset; 'realistic': jitter, occluded joint, left/right swap, spurious peak)",
              choices=CORRUPTION_PRESETS),
    ParamSpec("corruption_seed", "int", 0, "seed of the corruption draws (with the capture stamp of each set)",
              0, 2**31 - 1),
    ParamSpec("min_confidence", "float", 0.0, "blazepose source: joints below this visibility get an empty map",
              0.0, 1.0),
    ParamSpec("checkpoint", "str", "", "network source: project checkpoint (.pt, core.fusion format)"),
    ParamSpec("input_width", "int", 256, "network source: input width the whole image is resized to (px)", 8, 4096),
    ParamSpec("input_height", "int", 256, "network source: input height (px)", 8, 4096),
    ParamSpec("crop", "str", "whole", "network source: whole (the image resized), detector (person crops from "
              "BlazePose's person detector) or tracked (crops around the previous set's pose, triangulated from the "
              "network's own heatmaps; detector until one is tracked); crops need a square input and put the "
              "heatmaps on the heatmap_width x heatmap_height grid", choices=NETWORK_CROPS),
    ParamSpec("network_fusion", "str", "learned", "network source: the checkpoint's learned fusion layer, none, "
              "or the epipolar sum / max on the network's own grids (crops included)", choices=NETWORK_FUSIONS),
    ParamSpec("box_step", "float", 1.0, "network crops: boxes snap to this many heatmap px (0: exact), so crops "
              "that barely move reuse the fusion layer's epipolar operators", 0.0, 64.0),
    ParamSpec("heatmap_width", "int", 64, "ground_truth / blazepose: heatmap grid width (px), covering the whole image",
              2, 4096),
    ParamSpec("heatmap_height", "int", 64, "heatmap grid height (px)", 2, 4096),
    ParamSpec("sigma", "float", 2.0, "Gaussian standard deviation of rendered heatmaps (heatmap px)", 0.1, 100.0),
    ParamSpec("epipolar", "str", "none", "training-free epipolar fusion on top of the source",
              choices=EPIPOLAR_REDUCTIONS),
    ParamSpec("min_cameras", "int", 1, "fewest cameras of a set flushed after set_timeout", 1, 1024),
    ParamSpec("publish_preview", "bool", True, "publish <cam>/heatmaps/preview (rgb8)"),
    ParamSpec("motion_compensation", "bool", False, "move each view's heatmaps to the set's time along its own "
              "joint tracks (cameras not hardware-synchronized; core.timing.motion_compensation)"),
    TORCH_THREADS_PARAM,
) + _SET_PARAMS

RPSM_PARAMS = (
    CAMERAS_PARAM, RIG_PARAM,
    ParamSpec("method", "str", "rpsm", "3D stage: triangulated peaks, PSM, or recursive PSM", choices=POSE_METHODS),
    ParamSpec("limb_priors", "str", "", "limb-length priors YAML (empty: shipped H36M priors)"),
    ParamSpec("min_views", "int", 2, "fewest views a set needs to be estimated", 1, 1024),
    ParamSpec("world_frame", "str", "world", "frame_id of the published poses and markers"),
    ParamSpec("bins", "int", _DEFAULT.bins, "PSM grid points per axis at t = 0", 2, 96),
    ParamSpec("cube_size", "float", _DEFAULT.cube_size, "edge of the search cube around the root (m)", 0.1, 20.0),
    ParamSpec("epsilon", "float", _DEFAULT.epsilon, "limb-length tolerance of the pairwise term (m)", 0.0, 5.0),
    ParamSpec("passes", "int", _DEFAULT.passes, "RPSM refinement passes", 0, 60),
    ParamSpec("refine_grid", "int", _DEFAULT.refine_grid, "candidates per axis per refinement pass (2 or 3)", 2, 3),
    ParamSpec("outside_policy", "str", _DEFAULT.outside_policy, "unary of a point outside a view's grid",
              choices=OUTSIDE_POLICIES),
    ParamSpec("unary_floor", "float", _DEFAULT.unary_floor, "floor of the mean heatmap before the log", 1e-12, 1.0),
    ParamSpec("peak_method", "str", _DEFAULT.peak_method, "sub-pixel heatmap peak refinement",
              choices=SUBPIXEL_METHODS),
    ParamSpec("interpolation", "str", _DEFAULT.interpolation, "heatmap sampling at t = 0", choices=INTERPOLATIONS),
    ParamSpec("refine_interpolation", "str", _DEFAULT.refine_interpolation, "heatmap sampling in the passes",
              choices=INTERPOLATIONS),
    TORCH_THREADS_PARAM,
) + _SET_PARAMS

REPLAY_PARAMS = (
    ParamSpec("bag", "str", "", "the bag to play (rosbag2 folder)"),
    ParamSpec("rate", "float", 1.0, "playback speed factor (0: as fast as max_in_flight allows)", 0.0, 1000.0),
    ParamSpec("loop", "bool", False, "start again at the end"),
    ParamSpec("start_offset", "float", 0.0, "skip this much of the bag's start (s of bag time)", 0.0, 1e9),
    ParamSpec("remap", "str", "", "comma-separated topic renames 'FROM:=TO,...' applied to bag topics"),
    ParamSpec("topics", "str", "", "comma-separated bag topics to play (empty: all)"),
    ParamSpec("publish_clock", "bool", True, "publish /clock (bag time) as playback goes"),
    ParamSpec("max_in_flight", "int", 0, "frames published without a /human_pose_3d back (0: no limit)", 0, 1000),
    ParamSpec("frame_topic", "str", "", "bag topic whose messages count as frames (empty: the bag's "
              "/cam_0/image_raw, else /cam_0/image_raw/compressed)"),
    ParamSpec("in_flight_timeout", "float", 2.0, "a frame with no pose after this long is lost (s)", 0.01, 600.0),
    ParamSpec("wait_subscribers", "str", "", "comma-separated 'TOPIC=N' (N default 1): wait (up to 30 s) until "
              "these bag topics have N subscribers before playing"),
    ParamSpec("start_delay", "float", 0.5, "wait before the first message, for subscribers to match (s)",
              0.0, 60.0),
)

EVAL_PARAMS = (
    ParamSpec("output_dir", "str", "", "folder for eval.json and eval.md at shutdown (empty: none written)"),
    ParamSpec("pose_topic", "str", "/human_pose_3d", "estimated poses (PoseArray)"),
    ParamSpec("ground_truth_topic", "str", "/human_pose_3d/ground_truth", "ground-truth poses (PoseArray)"),
    ParamSpec("metadata_topic", "str", "/dataset/metadata", "dataset metadata JSON (action)"),
    ParamSpec("status_period", "float", 1.0, "period of the JSON status on eval/status (s)", 0.01, 3600.0),
)


def rpsm_config(values: dict) -> RpsmConfig:
    """RpsmConfig from rpsm_node's validated parameter values (people_node's, which have no ``torch_threads``,
    get ``DEFAULT_TORCH_THREADS``).
    """
    names = ("bins", "cube_size", "epsilon", "passes", "refine_grid", "outside_policy", "unary_floor",
             "peak_method", "interpolation", "refine_interpolation")
    return RpsmConfig(batch_size=1, torch_threads=values.get("torch_threads", DEFAULT_TORCH_THREADS),
                      **{n: values[n] for n in names})


#: Longest wait for the RPSM's numba kernels at node start (a cold compile took 13 s on a loaded core; the
#: on-disk cache loads in about 1 s).
COMPILE_WAIT_S = 120.0


def node_rpsm_config(values: dict, wait_kernels: bool = True) -> RpsmConfig:
    """``rpsm_config`` with its compiled kernels ready before the node subscribes, where its method uses them.

    Compiling in the background while sets flow holds the GIL long enough that a node lost 2-4 of 20 sets
    (test_graph_processes); waiting here moves that cost to start-up, where replay waits for subscribers.
    rpsm_node and people_node pass ``wait_kernels=False`` and use ``ros.kernel_start`` instead: the cache's kernels
    load before they subscribe, a cold cache is compiled by a child process while the numpy path serves.
    Triangulation never calls the kernels, so a node running it does not wait for them. torch (the PSM samples
    its heatmaps with it) is imported here for the same reason, and only for the methods that sample: an
    import of seconds on a loaded host would otherwise land on the first set.
    """
    config = rpsm_config(values)
    if values["method"] != "triangulation":
        # torch before the kernels, not beside them: imports in two threads at once can deadlock on module locks
        import torch  # noqa: F401

        if config.compiled and wait_kernels:  # False: the node runs ``kernel_warmup.KernelWarmup`` itself
            compiled.wait(COMPILE_WAIT_S)
    return config
