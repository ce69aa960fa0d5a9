"""Where cameras are and what they see: camera models, rotations, triangulation."""
