"""Several people: grouping detections across views (association), identities over time (tracking),
online smoothing per person and joint (filtering), and detector-like detections of real motion for
tests and benchmarks (simulated_detections).
"""
