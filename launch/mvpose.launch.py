"""Launch the mvpose graph on a real ROS 2 install: replay (optional) -> sync -> fusion -> rpsm (-> eval).

    ros2 launch mvpose_ros mvpose.launch.py bag:=/path/to/bag params_file:=/path/graph.yaml

Arguments: ``params_file`` (default: the installed config/graph.yaml), ``bag`` (empty: no replay_node,
e.g. live cameras), ``rate`` (replay speed), ``eval`` (true: also start eval_node), ``output_dir``
(eval report folder). Needs the ``launch`` / ``launch_ros`` packages of a ROS 2 install; they are not
installable from PyPI here, so the tests only compile this file and import it when ``launch`` is present.
"""

from pathlib import Path

from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

from launch import LaunchDescription


def _default_params() -> str:
    try:
        from ament_index_python.packages import get_package_share_directory

        return str(Path(get_package_share_directory("mvpose_ros")) / "config" / "graph.yaml")
    except Exception:  # not installed with colcon: the source tree
        return str(Path(__file__).resolve().parents[1] / "config" / "graph.yaml")


def generate_launch_description() -> LaunchDescription:
    """The graph's nodes, each reading its section of ``params_file``."""
    params = LaunchConfiguration("params_file")
    bag = LaunchConfiguration("bag")
    has_bag = PythonExpression(["'", bag, "' != ''"])
    graph = [Node(package="mvpose_ros", executable=name, name=name, output="screen", parameters=[params])
             for name in ("sync_node", "fusion_node", "rpsm_node")]
    replay = Node(package="mvpose_ros", executable="replay_node", name="replay_node", output="screen",
                  parameters=[params, {"bag": bag, "rate": LaunchConfiguration("rate")}],
                  condition=IfCondition(has_bag))
    evaluation = Node(package="mvpose_ros", executable="eval_node", name="eval_node", output="screen",
                      parameters=[params, {"output_dir": LaunchConfiguration("output_dir")}],
                      condition=IfCondition(LaunchConfiguration("eval")))
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=_default_params(), description="ROS 2 parameter file"),
        DeclareLaunchArgument("bag", default_value="", description="bag to replay (empty: live cameras)"),
        DeclareLaunchArgument("rate", default_value="1.0", description="replay speed factor"),
        DeclareLaunchArgument("eval", default_value="false", description="start eval_node"),
        DeclareLaunchArgument("output_dir", default_value="", description="eval report folder"),
        *graph, replay, evaluation,
    ])
