"""package.xml, setup.py and setup.cfg describe the same package."""

import ast
import configparser
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import mvpose_ros

ROOT = Path(__file__).resolve().parents[1]

#: package.xml dependency key -> the pip requirement that provides it.
ROSDEP_TO_PIP = {
    "rclpy": "ros-rclpy",
    "rmw_fastrtps_cpp": "ros-rmw-fastrtps-cpp",
    "sensor_msgs": "ros-sensor-msgs",
    "geometry_msgs": "ros-geometry-msgs",
    "visualization_msgs": "ros-visualization-msgs",
    "std_msgs": "ros-std-msgs",
    "rosgraph_msgs": "ros-rosgraph-msgs",
    "diagnostic_msgs": "ros-diagnostic-msgs",
    "python3-numpy": "numpy",
    "python3-opencv": "opencv-python-headless",
    "python3-yaml": "pyyaml",
    "python3-torch": "torch",
    "python3-rosbags-pip": "rosbags",
    "python3-matplotlib": "matplotlib",
    "python3-numba": "numba",
}


def setup_constants() -> dict:
    tree = ast.parse((ROOT / "setup.py").read_text())
    values = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name):
            try:
                values[node.targets[0].id] = ast.literal_eval(node.value)
            except ValueError:
                pass
    return values


def package_xml() -> ET.Element:
    return ET.parse(ROOT / "package.xml").getroot()


def test_format_3_ament_python():
    root = package_xml()
    assert root.get("format") == "3"
    assert root.find("export/build_type").text == "ament_python"


def test_name_and_version_agree():
    root, consts = package_xml(), setup_constants()
    assert root.find("name").text == consts["PACKAGE"] == "mvpose_ros"
    assert root.find("version").text == consts["VERSION"] == mvpose_ros.__version__


def test_dependencies_agree():
    root, consts = package_xml(), setup_constants()
    xml_deps = {e.text for e in root.findall("exec_depend")}
    unknown = xml_deps - ROSDEP_TO_PIP.keys()
    assert not unknown, f"package.xml exec_depends without a pip mapping: {unknown}"
    pip_deps = set(consts["INSTALL_REQUIRES"]) | set(consts["ROS_REQUIRES"])
    assert {ROSDEP_TO_PIP[d] for d in xml_deps} == pip_deps


def test_setup_cfg_installs_scripts_under_lib_package():
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    assert cfg["install"]["install_scripts"] == "$base/lib/mvpose_ros"
    assert cfg["develop"]["script_dir"] == "$base/lib/mvpose_ros"


def test_ament_marker_and_entry_points():
    assert (ROOT / "resource" / "mvpose_ros").is_file()
    names = [e.split("=")[0].strip() for e in setup_constants()["ENTRY_POINTS"]]
    assert names[0] == "mvpose"
    for name in names[1:]:
        assert name.endswith("_node"), name


def test_core_imports_without_rclpy():
    """Every core module imports in a process where rclpy cannot be imported."""
    code = (
        "import sys, pkgutil, importlib; sys.modules['rclpy'] = None\n"
        "import mvpose_ros.core as core\n"
        "for m in pkgutil.walk_packages(core.__path__, 'mvpose_ros.core.'):\n"
        "    importlib.import_module(m.name)\n"
        "print('ok')\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert result.returncode == 0, result.stderr


def test_exactly_one_opencv_distribution():
    """MediaPipe must not bring a second cv2 (opencv-contrib-python) beside opencv-python-headless."""
    from importlib.metadata import distributions

    names = {d.metadata["Name"].lower() for d in distributions()}
    opencv = sorted(n for n in names if n.startswith("opencv"))
    assert opencv == ["opencv-python-headless"], opencv
