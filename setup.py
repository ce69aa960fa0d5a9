"""ament_python packaging: the same tree builds with colcon and installs with pip."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "mvpose_ros"
VERSION = "0.1.0"

#: Runtime dependencies. ROS client libraries come from a ROS 2 install, or from PyPI with the
#: `ros` extra; torch is left unpinned here so GPU users may choose their CUDA build (the Makefile
#: pins the cheap CPU wheel).
INSTALL_REQUIRES = ["numpy", "torch", "opencv-python-headless", "rosbags", "pyyaml", "matplotlib", "numba"]
ROS_REQUIRES = [
    "ros-rclpy",
    "ros-rmw-fastrtps-cpp",
    "ros-sensor-msgs",
    "ros-geometry-msgs",
    "ros-visualization-msgs",
    "ros-std-msgs",
    "ros-rosgraph-msgs",
    "ros-diagnostic-msgs",
]
#: MediaPipe 0.10.14 (the last release that ships the BlazePose models) depends on opencv-contrib-python, a
#: second cv2 beside opencv-python-headless. Install it with `pip install --no-deps mediapipe==0.10.14` and
#: take the rest of what its pose solution needs from this extra (the Makefile does both).
BLAZEPOSE_REQUIRES = ["absl-py", "attrs", "flatbuffers", "protobuf<5", "matplotlib", "ai-edge-litert"]
#: cdflib reads the Human3.6M release's D3_Positions CDF files (`mvpose convert h36m`); the tests write such files.
H36M_REQUIRES = ["cdflib"]
TEST_REQUIRES = ["pytest", "ruff", "colcon-core", "colcon-ros", "colcon-python-setup-py", *H36M_REQUIRES]

#: Console entry points: the CLI, then one per node as they land.
ENTRY_POINTS = [
    "mvpose = mvpose_ros.cli:main",
    "sync_node = mvpose_ros.ros.nodes.sync_node:main",
    "replay_node = mvpose_ros.ros.nodes.replay_node:main",
    "fusion_node = mvpose_ros.ros.nodes.fusion_node:main",
    "rpsm_node = mvpose_ros.ros.nodes.rpsm_node:main",
    "eval_node = mvpose_ros.ros.nodes.eval_node:main",
    "camera_node = mvpose_ros.ros.nodes.camera_node:main",
    "people_2d_node = mvpose_ros.ros.nodes.people_2d_node:main",
    "people_node = mvpose_ros.ros.nodes.people_node:main",
]

setup(
    name=PACKAGE,
    version=VERSION,
    packages=find_packages(exclude=["test", "test.*", "bench", "bench.*"]),
    package_data={PACKAGE: ["data/*.yaml", "data/*/*.yaml", "data/*/*.npz", "data/*/*.xml", "data/*/*.pt"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.py")),
    ],
    install_requires=INSTALL_REQUIRES,
    extras_require={"ros": ROS_REQUIRES, "test": TEST_REQUIRES, "blazepose": BLAZEPOSE_REQUIRES,
                    "h36m": H36M_REQUIRES},
    python_requires=">=3.10",
    zip_safe=True,
    maintainer="mvpose_ros maintainers",
    maintainer_email="maintainers@users.noreply.mvposeros.example",
    description="Multi-view 3D human pose estimation (cross-view fusion + RPSM) for ROS 2",
    license="Apache-2.0",
    entry_points={"console_scripts": ENTRY_POINTS},
)
