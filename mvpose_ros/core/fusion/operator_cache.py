"""Per view pair operators of the camera-conditioned fusions, remembered by the geometry they came from.

A person crop changes the heatmap-grid camera of its view every set, and a fusion layer then needs new
epipolar operators (``set_cameras``). Many sets repeat a view's crop (a person standing still, boxes
snapped to a grid, views whose crop did not move), so the operators are kept per ordered pair (u, v),
keyed by both cameras' full geometry (``camera_geometry_key``) and what else the operator depends on: a
pair whose two crops did not change is reused even when the other views' crops did. Least recently used
entries are dropped once they hold more than ``max_bytes`` (a 4-view 32x32 band set with its weights is ~35 MB).
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict
from collections.abc import Callable, Hashable

import numpy as np
import torch

from mvpose_ros.core.geometry.camera import Camera
from mvpose_ros.errors import MvposeError

__all__ = ["camera_geometry_key", "PairOperatorCache"]


def camera_geometry_key(camera: Camera) -> tuple:
    """Everything a camera's pixel geometry depends on, hashable (name, size, K, R, t, distortion)."""
    return (camera.name, camera.width, camera.height, camera.dist_model, np.asarray(camera.K).tobytes(),
            np.asarray(camera.R).tobytes(), np.asarray(camera.t).tobytes(), np.asarray(camera.dist).tobytes())


def _nbytes(value: object) -> int:
    """Bytes held by a tensor, a tuple of tensors or a dataclass of them (the cache's budget unit)."""
    if isinstance(value, torch.Tensor):
        return int(value.numel() * value.element_size())
    if isinstance(value, tuple | list):
        return sum(_nbytes(v) for v in value)
    if dataclasses.is_dataclass(value):
        return sum(_nbytes(getattr(value, f.name)) for f in dataclasses.fields(value))
    return 0


class PairOperatorCache:
    """LRU of pair operators: ``get(tag, cam_u, cam_v, build)`` returns ``build()``'s value, built once per key.

    ``tag`` is whatever else the operator depends on (kind, band width, samples). ``hits`` / ``misses``
    count lookups. Raises MvposeError for a budget < 0 (0 keeps nothing: every lookup builds).
    """

    def __init__(self, max_bytes: int = 128 * 2**20) -> None:
        if int(max_bytes) < 0:
            raise MvposeError(f"pair operator cache: max_bytes must be >= 0, got {max_bytes!r}")
        self.max_bytes = int(max_bytes)
        self._items: OrderedDict[Hashable, tuple[object, int]] = OrderedDict()
        self._size = 0
        self.hits = self.misses = 0

    def __len__(self) -> int:
        return len(self._items)

    def get(self, tag: Hashable, cam_u: Camera, cam_v: Camera, build: Callable[[], object]) -> object:
        key = (tag, camera_geometry_key(cam_u), camera_geometry_key(cam_v))
        item = self._items.get(key)
        if item is not None:
            self.hits += 1
            self._items.move_to_end(key)
            return item[0]
        self.misses += 1
        value = build()
        size = _nbytes(value)
        if size <= self.max_bytes:
            self._items[key] = (value, size)
            self._size += size
            while self._size > self.max_bytes:
                _, (_, dropped) = self._items.popitem(last=False)
                self._size -= dropped
        return value

    def clear(self) -> None:
        self._items.clear()
        self._size = 0
