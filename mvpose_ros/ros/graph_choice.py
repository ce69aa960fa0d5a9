"""Which graph a parameter file runs (``mvpose run`` and the launch file share it), and how the people graph's
2D stage is split over processes (``people_2d_plan``: the launch file's ``people_2d_processes``).

Kept free of rclpy and of the nodes' parameter tables so the launch file can import it cheaply.
"""

from __future__ import annotations

from pathlib import Path

from mvpose_ros.errors import MvposeError
from mvpose_ros.ros.params import load_params_file

__all__ = ["GRAPH_CHOICES", "DEFAULT_CAMERAS", "people_graph", "resolve_graph", "split_cameras", "people_2d_plan"]

#: ``graph`` choices: the one-person graph (fusion_node -> rpsm_node), the people graph (people_2d_node ->
#: people_node), or 'auto' (the parameter file decides, as in ``mvpose run``).
GRAPH_CHOICES = ("auto", "person", "people")
#: The nodes' default ``cameras`` (``graph_params.CAMERAS_PARAM``; a test keeps the two equal).
DEFAULT_CAMERAS = ("cam_0", "cam_1", "cam_2", "cam_3")


def people_graph(config: str | Path | None) -> bool:
    """Whether the parameter file runs the people graph: a ``people_node`` section and none for fusion_node or
    rpsm_node (``config/graph.yaml`` holds all of them and runs the one-person graph).
    """
    if not config or not load_params_file(config, "people_node"):
        return False
    return not (load_params_file(config, "fusion_node") or load_params_file(config, "rpsm_node"))


def resolve_graph(graph: str, params_file: str | Path | None) -> str:
    """'person' or 'people' for ``graph`` ('auto': ``people_graph(params_file)`` picks); MvposeError otherwise."""
    choice = str(graph).strip().lower()
    if choice not in GRAPH_CHOICES:
        raise MvposeError(f"launch argument 'graph' must be one of {list(GRAPH_CHOICES)}, got '{graph}'")
    if choice == "auto":
        return "people" if people_graph(params_file) else "person"
    return choice


def split_cameras(cameras: list[str], processes: int) -> list[list[str]]:
    """``cameras`` dealt over ``processes`` groups in turn ({cam_0, cam_2}, {cam_1, cam_3} for 2 of 4): neighbouring
    cameras, which often see the same people, go to different processes. MvposeError for a count out of range.
    """
    if not isinstance(processes, int) or isinstance(processes, bool) or not 1 <= processes <= len(cameras):
        raise MvposeError(f"people_2d_processes must be an integer from 1 to the {len(cameras)} cameras, "
                          f"got {processes!r}")
    return [list(cameras[k::processes]) for k in range(processes)]


def _file_cameras(params_file: str | Path | None) -> list[str]:
    """The cameras of the people graph in ``params_file``: people_2d_node's, else people_node's, else sync_node's
    ``cameras``, else the nodes' default.
    """
    for node in ("people_2d_node", "people_node", "sync_node"):
        cameras = load_params_file(params_file, node).get("cameras") if params_file else None
        if cameras:
            if not isinstance(cameras, list) or not all(isinstance(c, str) for c in cameras):
                raise MvposeError(f"{params_file}: {node} 'cameras' must be a list of camera names, got {cameras!r}")
            return list(cameras)
    return list(DEFAULT_CAMERAS)


def people_2d_plan(params_file: str | Path | None, processes: int | str) -> list[tuple[str, dict]]:
    """The people_2d_node processes of the people graph: [(node name, parameter overrides)].

    One process: ``people_2d_node`` reading its own section of ``params_file``, no overrides. N processes:
    ``people_2d_node_<k>``, each with that section's parameters (a renamed node does not read the section of
    another name) and ``cameras`` = its group of ``split_cameras``; each reports its group on people_2d/sets
    and people_node takes a set once the groups cover its cameras (``ros.people_reports``).
    """
    try:
        count = int(str(processes).strip())
    except ValueError:
        raise MvposeError(f"people_2d_processes must be an integer, got {processes!r}") from None
    cameras = _file_cameras(params_file)
    groups = split_cameras(cameras, count)
    if count == 1:
        return [("people_2d_node", {})]
    section = load_params_file(params_file, "people_2d_node") if params_file else {}
    return [(f"people_2d_node_{k}", section | {"cameras": group}) for k, group in enumerate(groups)]
