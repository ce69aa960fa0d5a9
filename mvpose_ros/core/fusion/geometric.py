"""Cross-view fusion computed from calibration: epipolar Sum / Mean / Max, and a band fusion with learnable width.

``EpipolarFusion`` (the paper's training-free baselines): view u's pixel p receives, from each other
view v, the sum (line integral in v's pixels), mean or max of v's heatmap along p's epipolar line.
Sample positions are precomputed per pair by ``set_cameras``; applying is one ``grid_sample`` per
target view (bilinear, zero outside the grid).

``EpipolarBandFusion`` goes beyond the paper: its weights are a function of the camera pair only,
w(p, q) = scale * N(d(q, line_p); sigma) (+ an optional learned radial profile of the distance), with
``sigma`` and ``scale`` learned. Nothing is tied to one rig, so a model trained on one rig runs on
another after ``set_cameras``. With the Gaussian normalized across the band it starts at the Sum
baseline.

Both take the cameras of the heatmap grids (see ``mvpose_ros.core.fusion.epipolar``). One rig per
batch: call ``set_cameras`` again when crops or calibration change.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from mvpose_ros.core.fusion.epipolar import epipolar_band, epipolar_operator, epipolar_samples, ideal_grid
from mvpose_ros.core.fusion.fusion_layer import PairFusion, check_heatmaps
from mvpose_ros.core.fusion.operator_cache import PairOperatorCache, camera_geometry_key
from mvpose_ros.core.geometry.camera import Camera
from mvpose_ros.errors import MvposeError

__all__ = ["CameraFusion", "EpipolarFusion", "EpipolarBandFusion", "REDUCTIONS"]

REDUCTIONS = ("max", "sum", "mean")


def _int32_indices(band: tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, ...]:
    """A band (source, target, distance) with int32 indices: 12 instead of 20 bytes per entry in the cache."""
    return band[0].int(), band[1].int(), band[2]


class CameraFusion(PairFusion):
    """Base of the fusions computed from heatmap-grid cameras (``set_cameras`` precomputes per pair)."""

    def __init__(self, num_views: int, heatmap_size: Sequence[int], combination: str, self_weight: float,
                 other_weight: float | None):
        super().__init__(num_views, heatmap_size, combination, self_weight, other_weight)
        self._cache: dict = {}  # transposed CSR structure for backward passes
        #: Pair operators by the geometry of both grids: crops that repeat are not rebuilt (operator_cache).
        self.operator_cache = PairOperatorCache()
        self._cameras_key: tuple | None = None  # the set the current operators were built for

    def _unchanged(self, cams: Sequence[Camera]) -> bool:
        """Whether ``cams`` are the set the layer already holds operators for (then set_cameras does nothing)."""
        return tuple(camera_geometry_key(c) for c in cams) == self._cameras_key

    def _remember(self, cams: Sequence[Camera]) -> None:
        """The operators now held are those of ``cams`` (called once they are all built)."""
        self._cameras_key = tuple(camera_geometry_key(c) for c in cams)

    def _pair_operators(self, tag: tuple, cams: Sequence[Camera], build) -> list:
        """``build(cam_u, cam_v, ideal_v)`` of every pair, from ``operator_cache`` where the pair's grids repeat.

        ideal_v(): the source grid's homogeneous ideal pixels (``ideal_grid``), computed once per view.
        """
        ideal: dict[int, object] = {}

        def make(u: int, v: int):
            def ideal_v():
                if v not in ideal:
                    ideal[v] = ideal_grid(cams[v])
                return ideal[v]

            return build(cams[u], cams[v], ideal_v)

        return [self.operator_cache.get(tag, cams[u], cams[v], lambda u=u, v=v: make(u, v)) for u, v in self.pairs]

    @classmethod
    def for_cameras(cls, cameras: Sequence[Camera], **kwargs) -> CameraFusion:
        """Build for these heatmap-grid cameras (views and size taken from them)."""
        cams = list(cameras)
        return cls(len(cams), (cams[0].height, cams[0].width), cameras=cams, **kwargs)

    def set_cameras(self, cameras: Sequence[Camera]) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _checked_cameras(self, cameras: Sequence[Camera]) -> list[Camera]:
        """The cameras as a list; MvposeError unless one per view, each on the heatmap grid."""
        cams = list(cameras)
        h, w = self.heatmap_size
        if len(cams) != self.num_views:
            raise MvposeError(f"{self.kind} fusion: got {len(cams)} cameras for {self.num_views} views")
        for cam in cams:
            if (cam.height, cam.width) != (h, w):
                raise MvposeError(
                    f"{self.kind} fusion: camera '{cam.name}' grid is {cam.width}x{cam.height}, heatmaps are "
                    f"{w}x{h}; pass heatmap-grid cameras (Camera.scaled / Camera.with_affine)"
                )
        return cams


class EpipolarFusion(CameraFusion):
    """Training-free epipolar fusion; reduce 'max' (default: keeps the heatmap's peak scale), 'sum', 'mean'.

    Max gathers K bilinear samples per line (buffers, not saved: grid (P, HW, K, 2) normalized
    positions, valid (P, HW, K)). Sum and Mean are linear in the heatmap, so the same samples are
    pre-summed per pair into a sparse matrix (``epipolar_operator``) and applied as one CSR product.
    """

    kind = "epipolar"

    def __init__(self, num_views: int, heatmap_size: Sequence[int], reduce: str = "max",
                 num_samples: int | None = None, combination: str = "fixed", self_weight: float = 0.4,
                 other_weight: float | None = None, cameras: Sequence[Camera] | None = None):
        super().__init__(num_views, heatmap_size, combination, self_weight, other_weight)
        if reduce not in REDUCTIONS:
            raise MvposeError(f"parameter 'reduce' must be one of {REDUCTIONS}, got '{reduce}'")
        self.reduce, self.num_samples = reduce, num_samples
        for name in ("grid", "valid", "crow", "col", "values"):
            self.register_buffer(name, None, persistent=False)
        if cameras is not None:
            self.set_cameras(cameras)

    def set_cameras(self, cameras: Sequence[Camera]) -> None:
        """Precompute the samples (max) or the sparse operator (sum, mean) of every pair."""
        cams = self._checked_cameras(cameras)
        if self._unchanged(cams):
            return
        h, w = self.heatmap_size
        tag = (self.kind, self.reduce, self.num_samples)
        if self.reduce == "max":
            samples = self._pair_operators(tag, cams, lambda cu, cv, _: epipolar_samples(cu, cv, self.num_samples))
            scale = torch.tensor([2.0 / max(w - 1, 1), 2.0 / max(h - 1, 1)])
            self.grid = (torch.stack([s.uv for s in samples]) * scale - 1.0).to(self.source_views.device)
            self.valid = torch.stack([s.valid for s in samples]).to(self.source_views.device)
            self._remember(cams)
            return
        operators = self._pair_operators(tag, cams,
                                         lambda cu, cv, _: epipolar_operator(cu, cv, self.num_samples, self.reduce))
        self.crow, self.col, self.values = self._block_csr(*zip(*operators))
        self._cache.clear()
        self._remember(cams)

    def warp(self, heatmaps: torch.Tensor) -> torch.Tensor:
        """Heatmaps (B, V, J, h, w) -> warped (B, V, V-1, J, h, w), reduced along each epipolar line."""
        if self.grid is None and self.values is None:
            raise MvposeError("epipolar fusion: call set_cameras(heatmap-grid cameras) before use")
        check_heatmaps(heatmaps, self.num_views, self.heatmap_size, "epipolar fusion")
        if self.reduce != "max":
            return self._csr_warp(heatmaps, self.values, self.crow, self.col, self._cache)
        B, V, J, h, w = heatmaps.shape
        per_target = []
        for u in range(V):  # one grid_sample per target view, all its sources at once
            ks = slice(u * (V - 1), (u + 1) * (V - 1))
            sources = heatmaps[:, self.source_views[ks]].transpose(0, 1).reshape(-1, J, h, w)
            grid = self.grid[ks].to(heatmaps.dtype).repeat_interleave(B, 0)  # ((V-1) B, HW, K, 2)
            samples = F.grid_sample(sources, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
            valid = self.valid[ks, None, None]  # (V-1, 1, 1, HW, K)
            masked = torch.where(valid, samples.reshape(V - 1, B, J, h * w, -1), torch.finfo(samples.dtype).min)
            per_target.append(torch.where(valid.any(-1), masked.amax(-1), 0.0))
        return torch.stack(per_target).reshape(V, V - 1, B, J, h, w).permute(2, 0, 1, 3, 4, 5)

    def config(self) -> dict:
        return {**super().config(), "reduce": self.reduce, "num_samples": self.num_samples}


class EpipolarBandFusion(CameraFusion):
    """Geometry-conditioned learned fusion (see the module docstring); sparse, rig-independent parameters.

    sigma: initial band width (v's pixels), learned unless ``learn_sigma`` is False, kept in
    (0, max_sigma]; the band is cut at ``cutoff * max_sigma``. The Gaussian is normalized across
    the band (1 / (sqrt(2 pi) sigma)), so output ~ scale * line integral. profile_bins > 0 adds a
    learned piecewise-linear function of the distance (zero at start).
    """

    kind = "epipolar_band"

    def __init__(self, num_views: int, heatmap_size: Sequence[int], sigma: float = 1.0, max_sigma: float = 1.5,
                 cutoff: float = 3.0, learn_sigma: bool = True, scale: float = 1.0, profile_bins: int = 0,
                 combination: str = "fixed", self_weight: float = 0.4, other_weight: float | None = None,
                 cameras: Sequence[Camera] | None = None):
        super().__init__(num_views, heatmap_size, combination, self_weight, other_weight)
        if not 0 < sigma <= max_sigma:
            raise MvposeError(f"parameters need 0 < sigma <= max_sigma, got sigma={sigma}, max_sigma={max_sigma}")
        if not scale > 0 or not cutoff > 0 or profile_bins < 0:
            raise MvposeError("parameters 'scale' and 'cutoff' must be positive and 'profile_bins' >= 0")
        self.max_sigma, self.cutoff, self.profile_bins = float(max_sigma), float(cutoff), int(profile_bins)
        # sigma = max_sigma * sigmoid(raw): bounded so the precomputed band stays wide enough.
        raw = torch.tensor(math.log(sigma / (max_sigma - sigma)) if sigma < max_sigma else 8.0)
        self.raw_sigma = nn.Parameter(raw, requires_grad=learn_sigma)
        self.log_scale = nn.Parameter(torch.tensor(math.log(scale)))
        self.profile = nn.Parameter(torch.zeros(max(self.profile_bins, 1)), requires_grad=self.profile_bins > 0)
        for name in ("crow", "col", "distance"):
            self.register_buffer(name, None, persistent=False)
        self._weight_cache: dict = {}
        self._pair_bands: tuple | None = None
        if cameras is not None:
            self.set_cameras(cameras)

    @property
    def sigma(self) -> torch.Tensor:
        return self.max_sigma * torch.sigmoid(self.raw_sigma)

    @property
    def band_px(self) -> float:
        return self.cutoff * self.max_sigma

    def set_cameras(self, cameras: Sequence[Camera]) -> None:
        """Precompute, for every pair, the band of source pixels near each target pixel's line."""
        cams = self._checked_cameras(cameras)
        if self._unchanged(cams):
            return
        bands = self._pair_operators((self.kind, self.band_px), cams,
                                     lambda cu, cv, ideal: _int32_indices(epipolar_band(cu, cv, self.band_px,
                                                                                        ideal())))
        self.crow, self.col, self.distance = self._block_csr(*zip(*bands))
        self._cache.clear()
        self._weight_cache.clear()
        # Where the CSR order is the pairs' concatenation, inference weights are kept per pair as well.
        self._pair_bands = (cams, [band[2] for band in bands]) if self._concatenated else None
        self._remember(cams)

    def weights(self) -> torch.Tensor:
        """(nnz,) band weights in CSR order, differentiable in sigma, scale and the profile.

        Without autograd (inference) the weights are cached until a parameter or the cameras change, and
        per pair (``operator_cache``, by the parameters' values) so that a pair whose crops repeat is not
        weighted again.
        """
        if torch.is_grad_enabled():
            return self._weights(self.distance)
        params = (self.raw_sigma, self.log_scale, self.profile)
        key = (self.distance.data_ptr(), *(id(p) for p in params), *(p._version for p in params))
        if self._weight_cache.get("key") != key:
            self._weight_cache.update(key=key, weights=self._inference_weights())
        return self._weight_cache["weights"]

    def _inference_weights(self) -> torch.Tensor:
        if self._pair_bands is None:
            return self._weights(self.distance)
        cams, distances = self._pair_bands
        tag = ("weights", self.band_px, float(self.raw_sigma), float(self.log_scale), tuple(self.profile.tolist()))
        parts = [self.operator_cache.get(tag, cams[u], cams[v], lambda d=d: self._weights(d))
                 for (u, v), d in zip(self.pairs, distances)]
        return torch.cat(parts).to(self.distance.device)

    def _weights(self, d: torch.Tensor) -> torch.Tensor:
        sigma = self.sigma
        d = d.to(self.raw_sigma.device)
        gauss = torch.exp(-0.5 * (d / sigma) ** 2) / (math.sqrt(2.0 * math.pi) * sigma)
        w = torch.exp(self.log_scale) * gauss
        if self.profile_bins > 0:
            position = (d / self.band_px).clamp(0, 1) * (self.profile_bins - 1)
            low = position.floor().long().clamp(max=self.profile_bins - 1)
            high = (low + 1).clamp(max=self.profile_bins - 1)
            frac = position - low
            w = w + self.profile[low] * (1 - frac) + self.profile[high] * frac
        return w

    def warp(self, heatmaps: torch.Tensor) -> torch.Tensor:
        """Heatmaps (B, V, J, h, w) -> warped (B, V, V-1, J, h, w)."""
        if self.distance is None:
            raise MvposeError("epipolar_band fusion: call set_cameras(heatmap-grid cameras) before use")
        check_heatmaps(heatmaps, self.num_views, self.heatmap_size, "epipolar_band fusion")
        return self._csr_warp(heatmaps, self.weights(), self.crow, self.col, self._cache)

    def config(self) -> dict:
        return {**super().config(), "sigma": float(self.sigma.detach()), "max_sigma": self.max_sigma,
                "cutoff": self.cutoff, "learn_sigma": bool(self.raw_sigma.requires_grad),
                "scale": float(self.log_scale.detach().exp()), "profile_bins": self.profile_bins}
