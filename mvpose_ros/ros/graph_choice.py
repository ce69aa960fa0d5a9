"""Which graph a parameter file runs (``mvpose run`` and the launch file share it).

Kept free of rclpy and of the nodes' parameter tables so the launch file can import it cheaply.
"""

from __future__ import annotations

from pathlib import Path

from mvpose_ros.errors import MvposeError
from mvpose_ros.ros.params import load_params_file

__all__ = ["GRAPH_CHOICES", "people_graph", "resolve_graph"]

#: ``graph`` choices: the one-person graph (fusion_node -> rpsm_node), the people graph (people_2d_node ->
#: people_node), or 'auto' (the parameter file decides, as in ``mvpose run``).
GRAPH_CHOICES = ("auto", "person", "people")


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
