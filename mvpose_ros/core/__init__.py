"""Pure numpy/torch science: never imports rclpy."""
