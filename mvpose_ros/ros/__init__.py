"""rclpy glue: message conversion and thin nodes; the science stays in mvpose_ros.core."""
