"""The 2D stages of the graph: heatmap sources (ground truth, network, BlazePose), their previews, fusion on top.

A source turns one synchronized set (V images + their cameras, optionally 3D ground truth) into V
heatmap stacks (J, h, w) on each view's heatmap grid (``core.heatmaps.grid.heatmap_camera``).

``ground_truth`` renders the ground-truth joints (``core.heatmaps.grid.render_ground_truth``, optionally
corrupted): it exercises the 3D stage alone. ``network`` runs a project checkpoint
(``core.fusion``: pose ResNet + cross-view fusion: its learned layer, none, or the epipolar Sum / Max) on
the whole images resized to its input size, or on person crops placed by BlazePose's person detector or
the tracked pose (``stages.person_crops``).
``blazepose`` runs MediaPipe BlazePose on each view (``core.detectors.blazepose.BlazePoseHeatmapSource``;
``image_rgb8`` brings the decoded image to RGB first). ``EpipolarFuser`` applies the training-free
epipolar fusion (``core.fusion.EpipolarFusion``) on top of any source. ``SetHeatmapSource`` is the
one the fusion node runs: the source its parameters name, with their checks. torch and OpenCV are imported by
the functions that use them, so a fusion node rendering the ground truth starts without either.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence

import numpy as np

from mvpose_ros.core.geometry.camera import Camera
from mvpose_ros.core.heatmaps.corruption import corruption_preset, render_corrupted
from mvpose_ros.core.heatmaps.grid import heatmap_camera, render_ground_truth
from mvpose_ros.core.heatmaps.maps import flush_tiny
from mvpose_ros.errors import MvposeError
from mvpose_ros.stages.source_choices import EPIPOLAR_REDUCTIONS, HEATMAP_SOURCES, NETWORK_CROPS, NETWORK_FUSIONS

__all__ = ["HEATMAP_SOURCES", "NETWORK_FUSIONS", "EPIPOLAR_REDUCTIONS", "FUSE_FLOOR", "preview_rgb", "image_rgb8",
           "camera_key", "EpipolarFuser", "NetworkSource", "SetHeatmapSource"]

#: Heatmap values below this are set to 0 before epipolar fusion: rendered Gaussian tails are otherwise
#: float32 subnormals, and every operation on one is 10-50 times slower on x86 CPUs.
FUSE_FLOOR = 1e-6


def image_rgb8(pixels: np.ndarray, encoding: str, topic: str = "image") -> np.ndarray:
    """A decoded image (H, W, C) of ``encoding`` (rgb8 | bgr8 | rgba8 | bgra8 | mono8) -> (H, W, 3) uint8 RGB.

    Raises MvposeError naming ``topic`` for another encoding.
    """
    import cv2

    pixels = np.asarray(pixels)
    codes = {"rgb8": None, "bgr8": cv2.COLOR_BGR2RGB, "rgba8": cv2.COLOR_RGBA2RGB, "bgra8": cv2.COLOR_BGRA2RGB,
             "mono8": cv2.COLOR_GRAY2RGB}
    if encoding not in codes or pixels.dtype != np.uint8:
        raise MvposeError(f"{topic}: a detector needs an 8-bit image ({', '.join(codes)}), got '{encoding}' "
                          f"{pixels.dtype}")
    code = codes[encoding]
    return np.ascontiguousarray(pixels) if code is None else cv2.cvtColor(np.ascontiguousarray(pixels), code)


def camera_key(camera: Camera) -> tuple:
    """Everything a heatmap-grid camera's geometry depends on, hashable (``camera_geometry_key``)."""
    from mvpose_ros.core.fusion.operator_cache import camera_geometry_key

    return camera_geometry_key(camera)


def preview_rgb(maps: np.ndarray) -> np.ndarray:
    """(J, h, w) heatmaps -> (h, w, 3) uint8 RGB: the max over joints, scaled to [0, 255], JET colours."""
    import cv2

    peak = np.nan_to_num(np.max(np.asarray(maps, dtype=np.float32), axis=0), nan=0.0, posinf=0.0, neginf=0.0)
    top = float(peak.max())
    grey = np.zeros(peak.shape, np.uint8) if top <= 0 else np.clip(peak * (255.0 / top), 0, 255).astype(np.uint8)
    return cv2.cvtColor(cv2.applyColorMap(grey, cv2.COLORMAP_JET), cv2.COLOR_BGR2RGB)


class EpipolarFuser:
    """Epipolar fusion of a set's heatmaps; the operator is cached per camera set, the ``cache_size`` latest.

    The key holds everything the operator depends on (``camera_key``: intrinsics, pose and distortion of
    every view, in order), so a recalibrated rig or another camera subset builds a new one; least
    recently used operators are dropped beyond ``cache_size`` (a dense operator of a 4-view 64x64
    grid is tens of MB). Raises MvposeError for an unknown reduction or cache size < 1.
    """

    def __init__(self, reduce: str, cache_size: int = 4) -> None:
        if reduce not in EPIPOLAR_REDUCTIONS[1:]:
            raise MvposeError(f"epipolar reduction must be one of {list(EPIPOLAR_REDUCTIONS[1:])}, got '{reduce}'")
        if int(cache_size) < 1:
            raise MvposeError(f"epipolar fusion cache_size must be >= 1, got {cache_size!r}")
        self.reduce = reduce
        self.cache_size = int(cache_size)
        self._layers: OrderedDict[tuple, object] = OrderedDict()

    def layer(self, cameras: Sequence[Camera]):
        """The fusion layer of ``cameras`` (heatmap grids, in view order), built on first use."""
        from mvpose_ros.core.fusion.geometric import EpipolarFusion

        key = tuple(camera_key(c) for c in cameras)
        layer = self._layers.get(key)
        if layer is None:
            layer = self._layers[key] = EpipolarFusion.for_cameras(list(cameras), reduce=self.reduce)
            while len(self._layers) > self.cache_size:
                self._layers.popitem(last=False)
        else:
            self._layers.move_to_end(key)
        return layer

    def __call__(self, maps: np.ndarray, cameras: Sequence[Camera]) -> np.ndarray:
        """(V, J, h, w) heatmaps of ``cameras`` (heatmap grids) -> fused (V, J, h, w); V < 2 passes through.

        Values below ``FUSE_FLOOR`` are zeroed first (subnormal tails), and subnormals of the result too.
        """
        if len(cameras) < 2:
            return maps
        import torch

        layer = self.layer(cameras)
        x = np.array(maps, dtype=np.float32)
        x[np.abs(x) < FUSE_FLOOR] = 0.0
        with torch.no_grad():
            fused = layer(torch.from_numpy(x)[None])[0]
        return flush_tiny(fused.numpy())


class NetworkSource:
    """Heatmaps of a project checkpoint: images (H, W, 3) uint8 RGB, resized whole to ``input_size`` (w, h).

    fusion (``NETWORK_FUSIONS``): ``learned`` runs the model's own fusion layer when the set has as many
    views as it was built for (geometric kinds get the set's heatmap-grid cameras), else the backbone's
    per-view heatmaps; ``none`` the backbone alone; ``sum`` / ``max`` the training-free epipolar fusion
    (``core.fusion.EpipolarFusion``) on the backbone's heatmaps of the same grids. ``heatmaps`` runs on
    images already at the input size (person crops, ``stages.person_crops``). Raises MvposeError for an
    unreadable checkpoint or an unknown fusion.
    """

    def __init__(self, checkpoint: str, input_size: tuple[int, int] = (256, 256), fusion: str = "learned") -> None:
        from mvpose_ros.core.fusion.checkpoints import load_checkpoint

        if fusion not in NETWORK_FUSIONS:
            raise MvposeError(f"network fusion must be one of {list(NETWORK_FUSIONS)}, got '{fusion}'")
        self.model = load_checkpoint(checkpoint)
        self.fusion = fusion
        self.input_size = (int(input_size[0]), int(input_size[1]))
        stride = self.model.backbone.config.stride
        self.heatmap_size = (self.input_size[0] // stride, self.input_size[1] // stride)
        self._epipolar = None  # EpipolarFusion of the 'sum' / 'max' modes, built for the first set's view count

    def grid_camera(self, camera: Camera) -> Camera:
        """The heatmap-grid camera of an image camera (the whole image resized)."""
        return heatmap_camera(camera, *self.heatmap_size)

    def fusion_layer(self, views: int):
        """The layer that fuses ``views`` views' heatmaps in this mode, or None (per view)."""
        if self.fusion == "learned":
            fusion = self.model.fusion
            return fusion if fusion is not None and getattr(fusion, "num_views", None) == views else None
        if self.fusion == "none" or views < 2:
            return None
        if self._epipolar is None or self._epipolar.num_views != views:
            from mvpose_ros.core.fusion.geometric import EpipolarFusion

            w, h = self.heatmap_size
            self._epipolar = EpipolarFusion(views, (h, w), reduce=self.fusion)
        return self._epipolar

    def heatmaps(self, pixels: np.ndarray, grids: Sequence[Camera], affines: np.ndarray | None) -> np.ndarray:
        """(V, H, W, 3) uint8 RGB at the input size, their heatmap-grid cameras and image -> heatmap affines
        (V, 2, 3; a region fusion needs them: crops) -> (V, J, h, w) float32 heatmaps, fused as ``fusion`` says.
        """
        import torch

        from mvpose_ros.core.fusion.inputs import normalize_images
        from mvpose_ros.core.fusion.region_fusion import RegionCrossViewFusion

        x = normalize_images(np.asarray(pixels))  # (V, 3, H, W)
        layer = self.fusion_layer(len(grids))
        with torch.no_grad():
            maps = self.model.backbone(x)
            if layer is None:
                return maps.float().numpy()
            if isinstance(layer, RegionCrossViewFusion):
                if affines is None:
                    raise MvposeError("a checkpoint with a region fusion layer needs person crops (parameter "
                                      "'crop': detector | tracked; mvpose eval --crop), not whole images")
                return layer(maps[None], np.asarray(affines)[None])[0].float().numpy()
            if hasattr(layer, "set_cameras"):
                layer.set_cameras(grids)  # unchanged grids (whole images) or repeated crops: no rebuild
            return layer(maps[None])[0].float().numpy()

    def __call__(self, images: Sequence[np.ndarray], cameras: Sequence[Camera]) -> np.ndarray:
        """V images of ``cameras`` -> (V, J, h, w) float32 heatmaps on ``grid_camera`` grids."""
        import cv2

        resized = np.stack([cv2.resize(np.asarray(im), self.input_size, interpolation=cv2.INTER_AREA) for im in images])
        return self.heatmaps(resized, [self.grid_camera(c) for c in cameras], None)


class SetHeatmapSource:
    """One synchronized set -> (V, J, h, w) heatmaps from the source fusion_node's parameters name.

    source : one of ``HEATMAP_SOURCES``; heatmap_size : (w, h) of the ground-truth grids (a network's
    grid follows from its input size); sigma in heatmap pixels; checkpoint and input_size (w, h) for
    ``network``; corruption (``heatmap_corruption.CORRUPTION_PRESETS``) and its seed for
    ``ground_truth``; min_confidence for ``blazepose``. ``network`` also takes crop (``NETWORK_CROPS``:
    'whole' resizes the whole image, and the network's grid follows from its input size; 'detector' /
    'tracked' crop the person, ``stages.person_crops.CropNetwork``, heatmaps on ``heatmap_size`` grids),
    box_step (the crops' snapping grid, heatmap px) and fusion (``NETWORK_FUSIONS``). Raises MvposeError
    naming the parameter for a missing checkpoint, a corruption of another source, an unknown crop or
    fusion, or ``blazepose`` without MediaPipe.
    """

    def __init__(self, source: str, heatmap_size: tuple[int, int], sigma: float, checkpoint: str = "",
                 input_size: tuple[int, int] = (256, 256), corruption: str = "none", corruption_seed: int = 0,
                 min_confidence: float = 0.3, crop: str = "whole", fusion: str = "learned",
                 box_step: float = 1.0) -> None:
        if source not in HEATMAP_SOURCES:
            raise MvposeError(f"parameter 'source' must be one of {list(HEATMAP_SOURCES)}, got '{source}'")
        self.source, self.heatmap_size, self.sigma = source, (int(heatmap_size[0]), int(heatmap_size[1])), sigma
        self.corruption = corruption_preset(corruption, corruption_seed)
        if self.corruption.active and source != "ground_truth":
            raise MvposeError(f"parameter 'corruption' applies to source 'ground_truth' only, got source "
                              f"'{source}' with corruption '{corruption}'")
        self.network = self.detector = self.crops = None
        if source != "network" and (crop != "whole" or fusion != "learned"):
            raise MvposeError(f"parameters 'crop' and 'network_fusion' apply to source 'network' only, got source "
                              f"'{source}' with crop '{crop}', network_fusion '{fusion}'")
        if crop not in NETWORK_CROPS:
            raise MvposeError(f"parameter 'crop' must be one of {list(NETWORK_CROPS)}, got '{crop}'")
        if fusion not in NETWORK_FUSIONS:
            raise MvposeError(f"parameter 'network_fusion' must be one of {list(NETWORK_FUSIONS)}, got '{fusion}'")
        if source == "network":
            if not checkpoint:
                raise MvposeError("parameter 'checkpoint' is needed for source 'network'")
            self.network = NetworkSource(checkpoint, input_size, fusion)
            if crop != "whole":
                if input_size[0] != input_size[1]:
                    raise MvposeError(f"parameters 'input_width'/'input_height' must be equal for crop '{crop}' "
                                      f"(square person crops), got {input_size[0]} x {input_size[1]}")
                from mvpose_ros.stages.person_crops import CropNetwork, DetectorBoxes, TrackedBoxes

                boxes = DetectorBoxes()
                self.crops = CropNetwork(self.network, self.heatmap_size,
                                         boxes if crop == "detector" else TrackedBoxes(boxes), box_step)
        elif source == "blazepose":
            try:
                from mvpose_ros.core.detectors.blazepose import BlazePoseHeatmapSource

                self.detector = BlazePoseHeatmapSource(static_image_mode=True, min_confidence=min_confidence)
            except MvposeError as exc:
                raise MvposeError(f"parameter 'source' is 'blazepose' but MediaPipe is missing; install it with: "
                                  f"pip install .[blazepose]  (mediapipe==0.10.14) ({exc})") from exc

    @property
    def needs_images(self) -> bool:
        """Whether a set must carry its images (the ground truth needs none)."""
        return self.source != "ground_truth"

    def grid_camera(self, camera: Camera) -> Camera:
        """The camera of the heatmap grid the source draws on, for an image camera."""
        if self.crops is not None:
            return self.crops.grid_camera(camera)
        if self.network is not None:
            return self.network.grid_camera(camera)
        return heatmap_camera(camera, *self.heatmap_size)

    def __call__(self, grids: Sequence[Camera], images: Sequence[np.ndarray] | None = None,
                 ground_truth: np.ndarray | None = None, stamp_ns: int = 0) -> np.ndarray:
        """The set's heatmaps on ``grids`` (from ``grid_camera``).

        From RGB ``images`` (H, W, 3) uint8, or from ``ground_truth`` (J, 3) world metres, corrupted
        with draws seeded by ``stamp_ns``.
        """
        if self.crops is not None:
            return self.crops(grids, images, ground_truth, stamp_ns)
        if self.network is not None:
            return self.network(images, grids)
        if self.detector is not None:
            return self.detector(images, grids, self.sigma)
        if self.corruption.active:
            return render_corrupted(ground_truth, grids, self.heatmap_size, self.sigma, self.corruption, stamp_ns)
        return render_ground_truth(ground_truth, grids, self.sigma)

    def close(self) -> None:
        """Release the detector's MediaPipe graphs (a no-op for the other sources)."""
        if self.detector is not None:
            self.detector.close()
            self.detector = None
