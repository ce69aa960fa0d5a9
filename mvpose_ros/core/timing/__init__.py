"""Time across cameras: set synchronization policy and per-camera time offsets."""
