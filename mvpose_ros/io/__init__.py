"""Datasets to and from ROS 2 bags: the bag layout, writer, reader, and converters.

No rclpy here: bags are written and read with ``rosbags`` and its own typestore.
"""

__all__: list[str] = []
