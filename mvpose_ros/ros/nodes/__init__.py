"""Thin rclpy nodes, one module each, every one with a ``main`` entry point."""
