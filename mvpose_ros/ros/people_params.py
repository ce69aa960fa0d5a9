"""Parameters of the people graph's nodes (people_2d_node, people_node): one ParamSpec each.

people_node's ``people_tracker.*`` and ``people_filter.*`` parameters are the fields of
``core.people.tracking.TrackerConfig`` and ``core.people.filtering.FilterConfig`` (in graph.yaml as
the nested sections ``people_tracker:`` / ``people_filter:`` of its ``ros__parameters``, which ROS
flattens to dotted names); their own ``from_mapping`` checks them. Defaults match ``config/graph.yaml``.
"""

from __future__ import annotations

from dataclasses import fields

from mvpose_ros.core.people.filtering import FilterConfig
from mvpose_ros.core.people.tracking import TrackerConfig
from mvpose_ros.ros.graph_params import _SET_PARAMS, CAMERAS_PARAM, RIG_PARAM, RPSM_PARAMS
from mvpose_ros.ros.params import ParamSpec
from mvpose_ros.stages.people_sources import PEOPLE_SOURCES

__all__ = ["PEOPLE_2D_PARAMS", "PEOPLE_PARAMS", "SECTIONS", "detector_args", "section_values"]

#: people_node's nested sections: name -> parameter dataclass.
SECTIONS = {"people_tracker": TrackerConfig, "people_filter": FilterConfig}
_KIND = {bool: "bool", int: "int", float: "float", str: "str"}


def _section_specs(name: str, cls: type) -> tuple[ParamSpec, ...]:
    default = cls()
    return tuple(ParamSpec(f"{name}.{f.name}", _KIND[type(getattr(default, f.name))], getattr(default, f.name),
                           f"{name} '{f.name}' ({cls.__name__}; see its docstring)") for f in fields(cls))


def section_values(p: dict, name: str) -> dict:
    """The ``name.*`` parameter values of ``p`` as the mapping ``SECTIONS[name].from_mapping`` takes."""
    prefix = f"{name}."
    return {k[len(prefix):]: v for k, v in p.items() if k.startswith(prefix)}


PEOPLE_2D_PARAMS = (
    CAMERAS_PARAM, RIG_PARAM,
    ParamSpec("source", "str", "keypoints", "2D people source (keypoints: /humans_3d/ground_truth as a detector "
              "would report it, identities removed; blazepose_multi: BlazePose's models on each image)",
              choices=PEOPLE_SOURCES),
    ParamSpec("ground_truth_topic", "str", "/humans_3d/ground_truth", "keypoints source: everyone's 3D ground "
              "truth (PoseArray, blocks of J joints per person; /human_pose_3d/ground_truth is one person)"),
    ParamSpec("noise_px", "float", 0.0, "keypoints source: Gaussian pixel noise per joint and axis (px)", 0.0, 1000.0),
    ParamSpec("missed_joint", "float", 0.0, "keypoints source: chance a joint is missed", 0.0, 1.0),
    ParamSpec("spurious", "float", 0.0, "keypoints source: mean spurious people per view and set", 0.0, 100.0),
    ParamSpec("seed", "int", 0, "keypoints source: seed of the draws (with each set's stamp and view)", 0, 2**31 - 1),
    ParamSpec("detect_every", "int", 10, "blazepose_multi: frames between detector runs while all are tracked",
              1, 10000),
    ParamSpec("max_people", "int", 6, "blazepose_multi: people kept per image", 1, 64),
    ParamSpec("tile_every", "int", 0, "blazepose_multi: search one tile of the frame every this many frames "
              "(finds small people; 0: never)", 0, 10000),
    ParamSpec("tile_backoff", "int", 1, "blazepose_multi: each tile sweep that found nobody new doubles the frames "
              "between tiles, up to this many times tile_every (1: never; a new person or a lost track resets it)",
              1, 10000),
    ParamSpec("min_detection_score", "float", 0.5, "blazepose_multi: person detector threshold", 0.0, 1.0),
    ParamSpec("min_pose_score", "float", 0.5, "blazepose_multi: landmark pose score below which a crop is empty",
              0.0, 1.0),
    ParamSpec("min_height", "float", 0.1, "blazepose_multi: a new person's share of the image height", 0.0, 0.99),
    ParamSpec("min_cameras", "int", 1, "fewest cameras of a set flushed after set_timeout", 1, 1024),
    ParamSpec("decode_reduction", "int", 1, "blazepose_multi: decode compressed images at 1/this size (1, 2, 4 "
              "or 8; keypoints are published in full-size pixels)", 1, 8),
    ParamSpec("num_threads", "int", 1, "blazepose_multi: LiteRT interpreter threads (1: one core per 2D process; "
              "run more processes, each a camera subset, to use more cores)", 1, 64),
    ParamSpec("max_queue_delay", "float", 0.0, "s from sync_node's set report to the start of work on it above "
              "which the 2D nodes drop the same sets (a rule on the stamp, shared through their set reports; "
              "0: never; clocks of the machines synchronized)", 0.0, 3600.0),
    ParamSpec("max_queued_sets", "float", 3.0, "a queue delay under this many times the node's own work per set is "
              "not an overload (max_queue_delay > 0 only)", 0.0, 1000.0),
) + _SET_PARAMS

_RPSM_NAMES = ("limb_priors", "world_frame", "bins", "cube_size", "epsilon", "passes", "refine_grid",
               "outside_policy", "unary_floor", "peak_method", "interpolation", "refine_interpolation")
PEOPLE_PARAMS = (
    CAMERAS_PARAM, RIG_PARAM,
    ParamSpec("method", "str", "rpsm", "per-person 3D: the association's triangulation, or PSM / RPSM on "
              "Gaussian maps of that person's keypoints in the views that saw them",
              choices=("triangulation", "psm", "rpsm")),
    ParamSpec("threshold_px", "float", 25.0, "association gate and per-view reprojection bound (image px; "
              "about 25 for 1000 px images, scale with the image size)", 0.1, 10000.0),
    ParamSpec("min_views", "int", 2, "fewest views a person needs", 2, 1024),
    ParamSpec("min_confidence", "float", 0.3, "keypoints below this confidence are not used", 0.0, 1.0),
    ParamSpec("heatmap_width", "int", 64, "psm / rpsm: grid of the rendered maps (px)", 2, 4096),
    ParamSpec("heatmap_height", "int", 64, "psm / rpsm: grid height (px)", 2, 4096),
    ParamSpec("sigma", "float", 2.0, "psm / rpsm: Gaussian std of the rendered maps (grid px)", 0.1, 100.0),
) + tuple(s for s in RPSM_PARAMS if s.name in _RPSM_NAMES) + tuple(
    s for name, cls in SECTIONS.items() for s in _section_specs(name, cls)) + _SET_PARAMS


def detector_args(p: dict) -> dict:
    """``MultiPersonPose`` keyword arguments from people_2d_node's values."""
    return {k: p[k] for k in ("detect_every", "max_people", "tile_every", "tile_backoff", "min_detection_score",
                              "min_pose_score", "min_height", "num_threads")}
