"""Launch the mvpose graph on a real ROS 2 install: replay (optional) -> sync -> 2D stage -> 3D stage (-> eval).

    ros2 launch mvpose_ros mvpose.launch.py bag:=/path/to/bag params_file:=/path/graph.yaml
    ros2 launch mvpose_ros mvpose.launch.py bag:=/path/to/bag params_file:=config/graph_keypoints.yaml
    ros2 launch mvpose_ros mvpose.launch.py params_file:=config/graph_real_multi.yaml people_2d_processes:=2

Arguments: ``params_file`` (default: the installed config/graph.yaml), ``graph`` (``person``: fusion_node ->
rpsm_node, one skeleton; ``people``: people_2d_node -> people_node, several tracked people on
``/humans_3d/*``; ``auto``, the default: the people graph when ``params_file`` has a people_node section and
none for fusion_node or rpsm_node, as ``mvpose run`` decides), ``people_2d_processes`` (people graph: the
cameras dealt over this many people_2d_node processes, ``people_2d_node_<k>`` each with its ``cameras``
group, so the 2D stage uses as many cores; ``ros.graph_choice.people_2d_plan``), ``bag`` (empty: no
replay_node, e.g. live cameras), ``rate`` (replay speed), ``eval`` (true: also start eval_node),
``output_dir`` (eval report folder). Needs the ``launch`` / ``launch_ros`` packages of a ROS 2 install;
they are not installable from PyPI here, so they are imported inside the functions: the tests compile this
file, call ``graph_stages`` and ``stage_processes`` everywhere and build the description where ``launch``
is present.
"""

from pathlib import Path

#: The 2D and 3D stage nodes of each graph (sync_node feeds both).
GRAPH_STAGES = {"person": ("fusion_node", "rpsm_node"), "people": ("people_2d_node", "people_node")}


def _default_params() -> str:
    try:
        from ament_index_python.packages import get_package_share_directory

        return str(Path(get_package_share_directory("mvpose_ros")) / "config" / "graph.yaml")
    except Exception:  # not installed with colcon: the source tree
        return str(Path(__file__).resolve().parents[1] / "config" / "graph.yaml")


def graph_stages(graph: str, params_file: str) -> tuple[str, ...]:
    """The stage nodes the ``graph`` argument starts for ``params_file`` (MvposeError for an unknown graph)."""
    from mvpose_ros.ros.graph_choice import resolve_graph

    return GRAPH_STAGES[resolve_graph(graph, params_file)]


def stage_processes(graph: str, params_file: str, people_2d_processes: str = "1") -> list[tuple[str, str, dict]]:
    """(executable, node name, parameter overrides) of each stage process: the people graph's people_2d_node
    split over ``people_2d_processes`` (``people_2d_plan``); one process per stage otherwise.
    """
    from mvpose_ros.ros.graph_choice import people_2d_plan

    out = []
    for executable in graph_stages(graph, params_file):
        if executable == "people_2d_node":
            out += [(executable, name, extra) for name, extra in people_2d_plan(params_file, people_2d_processes)]
        else:
            out.append((executable, executable, {}))
    return out


def _stage_nodes(context) -> list:
    """The chosen graph's stage nodes, each reading its section of ``params_file`` (resolved at launch)."""
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    params = LaunchConfiguration("params_file").perform(context)
    plan = stage_processes(LaunchConfiguration("graph").perform(context), params,
                           LaunchConfiguration("people_2d_processes").perform(context))
    return [Node(package="mvpose_ros", executable=executable, name=name, output="screen",
                 parameters=[params] + ([extra] if extra else [])) for executable, name, extra in plan]


def generate_launch_description():
    """The graph's nodes, each reading its section of ``params_file``."""
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    from launch.conditions import IfCondition
    from launch.substitutions import LaunchConfiguration, PythonExpression
    from launch_ros.actions import Node

    from launch import LaunchDescription

    params = LaunchConfiguration("params_file")
    bag = LaunchConfiguration("bag")
    has_bag = PythonExpression(["'", bag, "' != ''"])
    sync = Node(package="mvpose_ros", executable="sync_node", name="sync_node", output="screen", parameters=[params])
    replay = Node(package="mvpose_ros", executable="replay_node", name="replay_node", output="screen",
                  parameters=[params, {"bag": bag, "rate": LaunchConfiguration("rate")}],
                  condition=IfCondition(has_bag))
    evaluation = Node(package="mvpose_ros", executable="eval_node", name="eval_node", output="screen",
                      parameters=[params, {"output_dir": LaunchConfiguration("output_dir")}],
                      condition=IfCondition(LaunchConfiguration("eval")))
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=_default_params(), description="ROS 2 parameter file"),
        DeclareLaunchArgument("graph", default_value="auto", choices=["auto", *GRAPH_STAGES],
                              description="person (fusion -> rpsm), people (people_2d -> people) or auto"),
        DeclareLaunchArgument("people_2d_processes", default_value="1",
                              description="people graph: people_2d_node processes, the cameras dealt over them"),
        DeclareLaunchArgument("bag", default_value="", description="bag to replay (empty: live cameras)"),
        DeclareLaunchArgument("rate", default_value="1.0", description="replay speed factor"),
        DeclareLaunchArgument("eval", default_value="false", description="start eval_node"),
        DeclareLaunchArgument("output_dir", default_value="", description="eval report folder"),
        sync, OpaqueFunction(function=_stage_nodes), replay, evaluation,
    ])
