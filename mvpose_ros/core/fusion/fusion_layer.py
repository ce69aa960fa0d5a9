"""The learned cross-view fusion layer (Qiu et al. 2019): per view pair a fully connected pixel map.

For every ordered pair (u, v), u != v, a (HW x HW) matrix maps view v's heatmap to view u's grid,
shared by all joint channels (one batched matmul, no loop over joints). Pairs are ordered as in the
official code: the other views of target view 0 in index order, then those of view 1, and so on
(``view_pairs``). A pair's matrix has the official orientation (HW_source, HW_target), applied as
``heatmap_v_flat @ W``.

View u's fused heatmap is ``mix[u, 0] * own + sum_k mix[u, k] * warped_from_kth_other``
(``ViewCombination``). Default: fixed weights, own 0.4 and the other views sharing the remaining
0.6 equally (0.2 each for 4 views: the official values); the official checkpoints were trained with
these, and fixed weights keep the fused map on the scale of the target. ``combination='learned'``
makes the (V, V) mix a parameter initialized to the same values.

Memory: V (V-1) (HW)^2 weights; 64x64 with 4 views is 201 M (805 MB fp32). Hence ``dtype``
(fp16/bf16 storage; the matmul runs in that dtype, meant for inference) and the sparse variant,
which keeps only weights near the epipolar line (``SparseCrossViewFusion.from_geometry``).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from mvpose_ros.core.fusion.epipolar import epipolar_band_mask, epipolar_matrix
from mvpose_ros.core.fusion.sparse_ops import csr_matmul, csr_structure
from mvpose_ros.core.geometry.camera import Camera
from mvpose_ros.errors import MvposeError

__all__ = [
    "view_pairs",
    "PairFusion",
    "ViewCombination",
    "CrossViewFusion",
    "SparseCrossViewFusion",
    "module_bytes",
    "check_heatmaps",
    "DTYPES",
]

#: Weight dtypes by name (checkpoint configs store the name).
DTYPES = {"float32": torch.float32, "float16": torch.float16, "bfloat16": torch.bfloat16}
_INITS = ("zeros", "normal", "uniform")


def view_pairs(num_views: int) -> list[tuple[int, int]]:
    """Ordered (target u, source v) pairs, u != v, in the official order (targets, then sources)."""
    return [(u, v) for u in range(num_views) for v in range(num_views) if v != u]


def module_bytes(module: nn.Module) -> int:
    """Bytes held by a module's parameters and buffers (persistent or not)."""
    tensors = list(module.parameters()) + list(module.buffers())
    return sum(t.numel() * t.element_size() for t in tensors)


def check_heatmaps(x: torch.Tensor, num_views: int, size: tuple[int, int], what: str) -> None:
    """Raise MvposeError unless x is (B, num_views, J, h, w) with (h, w) == size."""
    if x.ndim != 5 or x.shape[1] != num_views or tuple(x.shape[-2:]) != tuple(size):
        raise MvposeError(
            f"{what}: heatmaps must be (B, {num_views}, J, {size[0]}, {size[1]}), got {tuple(x.shape)}"
        )


def _sorted_pairs(targets: torch.Tensor, sources: torch.Tensor, num_pixels: int) -> bool:
    """Whether one pair's entries are sorted by target, then source (the order the epipolar builders give)."""
    if targets.numel() < 2:
        return True
    keys = targets.long() * num_pixels + sources.long()
    return bool((keys[1:] >= keys[:-1]).all())


def _dtype(name: str | torch.dtype) -> torch.dtype:
    if isinstance(name, torch.dtype):
        return name
    if name not in DTYPES:
        raise MvposeError(f"parameter 'dtype' must be one of {list(DTYPES)}, got '{name}'")
    return DTYPES[name]


def _dtype_name(dtype: torch.dtype) -> str:
    return {v: k for k, v in DTYPES.items()}[dtype]


class ViewCombination(nn.Module):
    """Mixes each view's own heatmap with the maps warped from the other views.

    mix (V, V): row u, column 0 weights view u's own heatmap, column k >= 1 the k-th other view
    (index order). mode 'fixed' (buffer) or 'learned' (parameter), both starting at own
    ``self_weight`` and ``other_weight`` per other view (default (1 - self_weight) / (V - 1)).
    """

    def __init__(self, num_views: int, mode: str = "fixed", self_weight: float = 0.4,
                 other_weight: float | None = None):
        super().__init__()
        if num_views < 2:
            raise MvposeError(f"parameter 'num_views' must be at least 2 for fusion, got {num_views}")
        if mode not in ("fixed", "learned"):
            raise MvposeError(f"parameter 'combination' must be 'fixed' or 'learned', got '{mode}'")
        self.mode, self.self_weight = mode, float(self_weight)
        self.other_weight = (1.0 - self_weight) / (num_views - 1) if other_weight is None else float(other_weight)
        mix = torch.full((num_views, num_views), self.other_weight)
        mix[:, 0] = self.self_weight
        if mode == "learned":
            self.mix = nn.Parameter(mix)
        else:
            self.register_buffer("mix", mix, persistent=False)

    def forward(self, own: torch.Tensor, warped: torch.Tensor) -> torch.Tensor:
        """Mix own (B, V, J, ...) and warped (B, V, V-1, J, ...) into fused (B, V, J, ...)."""
        mix = self.mix.to(own.dtype)
        shape = (1, -1) + (1,) * (own.ndim - 2)
        fused = own * mix[:, 0].reshape(shape)
        return fused + torch.einsum("uk,buk...->bu...", mix[:, 1:], warped.to(own.dtype))

    def config(self) -> dict:
        return {"combination": self.mode, "self_weight": self.self_weight, "other_weight": self.other_weight}


class PairFusion(nn.Module):
    """Base of all fusion layers: forward = combination(own, warp(own)); subclasses define ``warp``."""

    kind = ""

    def __init__(self, num_views: int, heatmap_size: Sequence[int], combination: str, self_weight: float,
                 other_weight: float | None):
        super().__init__()
        self.num_views = int(num_views)
        self.heatmap_size = (int(heatmap_size[0]), int(heatmap_size[1]))
        self.pairs = view_pairs(self.num_views)
        self.combination = ViewCombination(self.num_views, combination, self_weight, other_weight)
        self.register_buffer("source_views", torch.tensor([v for _, v in self.pairs]), persistent=False)
        self._concatenated = False  # the last _block_csr's data order is the pairs' concatenation

    @property
    def num_pixels(self) -> int:
        return self.heatmap_size[0] * self.heatmap_size[1]

    def warp(self, heatmaps: torch.Tensor) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def forward(self, heatmaps: torch.Tensor) -> torch.Tensor:
        """Heatmaps (B, V, J, h, w) -> fused heatmaps (B, V, J, h, w)."""
        return self.combination(heatmaps, self.warp(heatmaps))

    def _unflatten(self, warped: torch.Tensor, batch: int, joints: int) -> torch.Tensor:
        """(P, B, J, HW) -> (B, V, V-1, J, h, w)."""
        V, (h, w) = self.num_views, self.heatmap_size
        return warped.reshape(V, V - 1, batch, joints, h, w).permute(2, 0, 1, 3, 4, 5)

    @property
    def matrix_shape(self) -> tuple[int, int]:
        """Shape of the block matrix of sparse variants: (P * HW targets, V * HW sources)."""
        return len(self.pairs) * self.num_pixels, self.num_views * self.num_pixels

    def _block_csr(self, sources: Sequence[torch.Tensor], targets: Sequence[torch.Tensor],
                   data: Sequence[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Per pair k: source pixels, target pixels, per-entry data -> (crow, col, data in CSR order).

        Placed on the layer's device. Row ``k * HW + target``, column ``v_k * HW + source``.
        """
        if len(sources) != len(self.pairs) or len(targets) != len(self.pairs) or len(data) != len(self.pairs):
            raise MvposeError(f"{self.kind} fusion needs one pattern per view pair ({len(self.pairs)})")
        hw = self.num_pixels
        device = self.source_views.device
        self._concatenated = all(_sorted_pairs(t, s, hw) for t, s in zip(targets, sources))
        if self._concatenated:
            # Each pair sorted by (target, source) and pairs in row order: the concatenation is already CSR.
            counts = torch.cat([torch.bincount(t.long(), minlength=hw) for t in targets])
            crow = torch.zeros(len(counts) + 1, dtype=torch.int64)
            crow[1:] = torch.cumsum(counts, 0)
            col = torch.cat([(self.pairs[k][1] * hw + s.long()).int() for k, s in enumerate(sources)])
            return crow.int().to(device), col.to(device), torch.cat(list(data)).to(device)
        rows = torch.cat([k * hw + t.long() for k, t in enumerate(targets)])
        cols = torch.cat([self.pairs[k][1] * hw + s.long() for k, s in enumerate(sources)])
        crow, col, order = csr_structure(rows, cols, self.matrix_shape[0])
        return crow.to(device), col.to(device), torch.cat(list(data))[order].to(device)

    def _csr_warp(self, heatmaps: torch.Tensor, values: torch.Tensor, crow: torch.Tensor, col: torch.Tensor,
                  cache: dict) -> torch.Tensor:
        """Heatmaps (B, V, J, h, w) through the block CSR matrix -> warped (B, V, V-1, J, h, w)."""
        B, V, J = heatmaps.shape[:3]
        columns = heatmaps.reshape(B, V, J, -1).permute(1, 3, 0, 2).reshape(V * self.num_pixels, B * J)
        out = csr_matmul(values, columns, crow, col, self.matrix_shape, cache)
        warped = out.reshape(len(self.pairs), self.num_pixels, B, J).permute(0, 2, 3, 1)
        return self._unflatten(warped, B, J)

    def config(self) -> dict:
        return {"kind": self.kind, "num_views": self.num_views, "heatmap_size": list(self.heatmap_size),
                **self.combination.config()}


class CrossViewFusion(PairFusion):
    """Dense learned fusion: ``weight`` (P, HW, HW), P = V (V-1), pair order of ``view_pairs``.

    init: 'zeros' (fused starts as self_weight * own), 'normal' (std ``init_std``), 'uniform'
    (U(0, 0.1), the official init); ``from_geometry`` starts from the epipolar Sum baseline.
    """

    kind = "dense"

    def __init__(self, num_views: int, heatmap_size: Sequence[int], combination: str = "fixed",
                 self_weight: float = 0.4, other_weight: float | None = None, dtype: str | torch.dtype = "float32",
                 init: str = "zeros", init_std: float = 1e-3):
        super().__init__(num_views, heatmap_size, combination, self_weight, other_weight)
        hw = self.num_pixels
        self.weight = nn.Parameter(torch.empty(len(self.pairs), hw, hw, dtype=_dtype(dtype)))
        self.reset_parameters(init, init_std)

    def reset_parameters(self, init: str = "zeros", init_std: float = 1e-3) -> None:
        """Re-initialize the weights (see the class docstring)."""
        if init not in _INITS:
            raise MvposeError(f"parameter 'init' must be one of {_INITS} (or use from_geometry), got '{init}'")
        with torch.no_grad():
            if init == "zeros":
                self.weight.zero_()
            elif init == "normal":
                self.weight.normal_(0.0, init_std)
            else:
                self.weight.uniform_(0.0, 0.1)

    @classmethod
    def from_geometry(cls, cameras: Sequence[Camera], reduce: str = "sum", num_samples: int | None = None,
                      **kwargs) -> CrossViewFusion:
        """Weights set to the epipolar Sum (or Mean) operator of the heatmap-grid cameras."""
        cams = list(cameras)
        layer = cls(len(cams), (cams[0].height, cams[0].width), **kwargs)
        with torch.no_grad():
            for k, (u, v) in enumerate(layer.pairs):
                layer.weight[k] = epipolar_matrix(cams[u], cams[v], num_samples, reduce)
        return layer

    def warp(self, heatmaps: torch.Tensor) -> torch.Tensor:
        """Heatmaps (B, V, J, h, w) -> warped (B, V, V-1, J, h, w): entry [:, u, k] comes from u's k-th other."""
        check_heatmaps(heatmaps, self.num_views, self.heatmap_size, "dense fusion")
        B, V, J = heatmaps.shape[:3]
        flat = heatmaps.reshape(B, V, J, -1).transpose(0, 1).reshape(V, B * J, -1)
        sources = flat[self.source_views].to(self.weight.dtype)  # (P, B*J, HW)
        warped = torch.bmm(sources, self.weight).to(heatmaps.dtype)
        return self._unflatten(warped.reshape(len(self.pairs), B, J, -1), B, J)

    def config(self) -> dict:
        return {**super().config(), "dtype": _dtype_name(self.weight.dtype)}


class SparseCrossViewFusion(PairFusion):
    """Learned fusion keeping only chosen weights (e.g. near the epipolar line) in one block CSR matrix.

    Row ``k * HW + p`` (pair k, target pixel p), column ``v_k * HW + q`` (source view, pixel q);
    ``values`` (nnz,) is the parameter, ``crow``/``col`` int32 buffers hold the pattern. ``nnz`` lets a
    checkpoint loader allocate it before loading. Values may be stored as fp16/bf16; the product is
    computed in float32.
    """

    kind = "sparse"

    def __init__(self, num_views: int, heatmap_size: Sequence[int], nnz: int = 0, combination: str = "fixed",
                 self_weight: float = 0.4, other_weight: float | None = None, dtype: str | torch.dtype = "float32"):
        super().__init__(num_views, heatmap_size, combination, self_weight, other_weight)
        rows = len(self.pairs) * self.num_pixels
        self.register_buffer("crow", torch.zeros(rows + 1, dtype=torch.int32))
        self.register_buffer("col", torch.zeros(int(nnz), dtype=torch.int32))
        self.values = nn.Parameter(torch.zeros(int(nnz), dtype=_dtype(dtype)))
        self._cache: dict = {}

    @property
    def nnz(self) -> int:
        return self.values.numel()

    def set_pattern(self, sources: Sequence[torch.Tensor], targets: Sequence[torch.Tensor],
                    values: Sequence[torch.Tensor] | None = None) -> None:
        """Per pair k: source pixels (nnz_k,), target pixels (nnz_k,), optional values; positions unique."""
        if values is None:
            values = [torch.zeros(len(s)) for s in sources]
        self.crow, self.col, vals = self._block_csr(sources, targets, [v.float() for v in values])
        self.values = nn.Parameter(vals.to(self.values.dtype))
        self._cache.clear()

    @classmethod
    def from_dense(cls, dense: CrossViewFusion, masks: torch.Tensor) -> SparseCrossViewFusion:
        """Keep ``dense``'s weights where masks (P, HW, HW) bool (source, target) is True."""
        layer = cls(dense.num_views, dense.heatmap_size, dtype=dense.weight.dtype, **_combination_kwargs(dense))
        if tuple(masks.shape) != tuple(dense.weight.shape):
            raise MvposeError(f"sparse fusion mask must be {tuple(dense.weight.shape)}, got {tuple(masks.shape)}")
        picked = [torch.nonzero(m, as_tuple=True) for m in masks]
        values = [dense.weight.detach()[k][s, t] for k, (s, t) in enumerate(picked)]
        layer.set_pattern([s for s, _ in picked], [t for _, t in picked], values)
        layer.combination.load_state_dict(dense.combination.state_dict())
        return layer

    @classmethod
    def from_geometry(cls, cameras: Sequence[Camera], band_px: float = 2.0, init: str = "epipolar",
                      num_samples: int | None = None, **kwargs) -> SparseCrossViewFusion:
        """Pattern: the epipolar band of ``band_px`` (plus the Sum operator's taps); init 'epipolar' or 'zeros'.

        With 'epipolar' the layer equals ``CrossViewFusion.from_geometry(cameras, 'sum')``.
        """
        if init not in ("epipolar", "zeros"):
            raise MvposeError(f"parameter 'init' must be 'epipolar' or 'zeros', got '{init}'")
        cams = list(cameras)
        layer = cls(len(cams), (cams[0].height, cams[0].width), **kwargs)
        sources, targets, values = [], [], []
        for u, v in layer.pairs:
            operator = epipolar_matrix(cams[u], cams[v], num_samples, "sum").T.contiguous()  # (target, source)
            keep = epipolar_band_mask(cams[u], cams[v], band_px).T.contiguous() | (operator > 0)
            target, source = torch.nonzero(keep, as_tuple=True)  # target-major: CSR order
            sources.append(source)
            targets.append(target)
            values.append(operator[target, source] if init == "epipolar" else torch.zeros(len(source)))
        layer.set_pattern(sources, targets, values)
        return layer

    def to_dense(self) -> torch.Tensor:
        """(P, HW, HW) float32 dense weights in the dense layer's (source, target) orientation."""
        hw, P = self.num_pixels, len(self.pairs)
        rows = torch.repeat_interleave(torch.arange(P * hw), self.crow.long().diff())
        cols = self.col.long()
        dense = torch.zeros(P, hw, hw)
        dense[rows // hw, cols % hw, rows % hw] = self.values.detach().float()
        return dense

    def warp(self, heatmaps: torch.Tensor) -> torch.Tensor:
        """Heatmaps (B, V, J, h, w) -> warped (B, V, V-1, J, h, w), as ``CrossViewFusion.warp``."""
        check_heatmaps(heatmaps, self.num_views, self.heatmap_size, "sparse fusion")
        return self._csr_warp(heatmaps, self.values, self.crow, self.col, self._cache)

    def config(self) -> dict:
        return {**super().config(), "nnz": self.nnz, "dtype": _dtype_name(self.values.dtype)}


def _combination_kwargs(layer: PairFusion) -> dict:
    c = layer.combination
    return {"combination": c.mode, "self_weight": c.self_weight, "other_weight": c.other_weight}
