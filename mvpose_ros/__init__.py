"""mvpose_ros: multi-view 3D human pose (cross-view fusion + RPSM) for ROS 2."""

__version__ = "0.1.0"
__all__ = ["__version__"]
