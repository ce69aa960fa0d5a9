"""Joint heatmaps: render Gaussians, sample bilinearly, find sub-pixel peaks, map between pixel grids.

Conventions: pixel centres sit at integer coordinates, so pixel (0, 0) covers [-0.5, 0.5]^2 and an
image of width W spans u in [-0.5, W - 0.5]. Points are (u, v) = (column, row). Maps are float32,
shape ``(..., H, W)``. Affine maps are (..., 2, 3) matrices acting on (u, v, 1).

torch is imported by the sampling functions that use it, not with the module: the affines, peaks and
renders serve triangulation and the graph's parameter tables, whose processes then start without it.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np

from mvpose_ros.errors import MvposeError

if TYPE_CHECKING:
    import torch

__all__ = [
    "render_gaussians",
    "sample_bilinear",
    "sample_torch",
    "sample_flat",
    "argmax_subpixel",
    "SUBPIXEL_METHODS",
    "INTERPOLATIONS",
    "apply_affine",
    "invert_affine",
    "compose_affine",
    "crop_affine",
    "resize_affine",
    "heatmap_affine",
    "torch_threads",
    "flush_tiny",
    "TINY",
]

#: Interpolations of ``sample_bilinear`` / ``sample_torch``. ``bilinear`` and ``bicubic`` are torch's
#: grid_sample (bicubic: cubic convolution with a = -0.75, fast; it reproduces constants but not ramps and
#: shifts a sampled Gaussian's peak by up to 0.08 px); ``catmull_rom`` is cubic convolution with a = -0.5
#: (reproduces quadratics, peak shift <= 0.04 px), written here and about 30 times slower.
INTERPOLATIONS = ("bilinear", "bicubic", "catmull_rom")

_TAIL = 1e-18  # render_gaussians: smaller separable factors become 0
#: Values whose magnitude is below this are denormal-prone and treated as 0 (``flush_tiny``).
TINY = 1e-30

#: Peak refinements of ``argmax_subpixel``.
#: ``gaussian``: parabola through the log of the peak and its two neighbours per axis (exact for a
#: sampled Gaussian; falls back to ``quadratic`` where a neighbour is not positive).
#: ``quadratic``: parabola through the raw values (second-order Taylor step), offset clipped to +-0.5.
#: ``quarter``: the SimpleBaselines rule, a 0.25 px shift towards the larger neighbour.
#: ``none``: the integer argmax.
SUBPIXEL_METHODS = ("gaussian", "quadratic", "quarter", "none")


@contextmanager
def torch_threads(count: int | None) -> Iterator[None]:
    """Run the block with ``count`` torch intra-op threads (None: unchanged), restoring the old count.

    The sampling ops here are small and many; on a busy machine OpenMP workers that spin-wait for a
    core make them 10 to 50 times slower, so callers in hot loops use one thread.
    """
    import torch

    previous = torch.get_num_threads()
    if count is not None and count != previous:
        torch.set_num_threads(int(count))
    try:
        yield
    finally:
        if torch.get_num_threads() != previous:
            torch.set_num_threads(previous)


def _grid_size(width: int, height: int) -> tuple[int, int]:
    if int(width) != width or int(height) != height or width < 1 or height < 1:
        raise MvposeError(f"heatmap size must be positive integers, got width={width!r} height={height!r}")
    return int(width), int(height)


def render_gaussians(
    points: np.ndarray,
    width: int,
    height: int,
    sigma: float,
    amplitude: np.ndarray | float | None = None,
) -> np.ndarray:
    """Render one isotropic Gaussian per point, ``amplitude * exp(-d^2 / (2 sigma^2))``.

    points : (..., J, 2) peak positions (u, v) in the grid's pixels; a NaN point gives an all-zero map.
    width, height : grid size in pixels; sigma : standard deviation in pixels (> 0).
    amplitude : (..., J) or scalar peak heights (e.g. confidences), default 1; NaN counts as 0.
    Returns (..., J, height, width) float32; each separable factor below 1e-18 is set to 0 (no denormal
    floats). Costs O(J (H + W)) exponentials plus one outer product per map. Raises MvposeError on a bad
    size, sigma or shape.
    """
    width, height = _grid_size(width, height)
    if not np.isfinite(sigma) or sigma <= 0:
        raise MvposeError(f"argument 'sigma' must be a positive number, got {sigma!r}")
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim < 2 or pts.shape[-1] != 2:
        raise MvposeError(f"argument 'points' must have shape (..., J, 2), got {pts.shape}")
    valid = np.all(np.isfinite(pts), axis=-1)
    amp = np.ones(pts.shape[:-1]) if amplitude is None else np.asarray(amplitude, dtype=np.float64)
    try:
        amp = np.broadcast_to(amp, pts.shape[:-1])
    except ValueError as exc:
        raise MvposeError(f"argument 'amplitude' must broadcast to {pts.shape[:-1]}, got {amp.shape}") from exc
    amp = np.where(valid & np.isfinite(amp), amp, 0.0).astype(np.float32)
    pts = np.where(valid[..., None], pts, 0.0)
    inv = 1.0 / (2.0 * sigma * sigma)
    gx = np.exp(-((np.arange(width) - pts[..., 0:1]) ** 2) * inv).astype(np.float32)  # (..., J, W)
    gy = np.exp(-((np.arange(height) - pts[..., 1:2]) ** 2) * inv).astype(np.float32)  # (..., J, H)
    gy *= amp[..., None]
    # Flush the far tails: products of factors >= 1e-18 stay normal floats; denormal floats would make
    # every later operation on the maps (sampling, sums) several times slower.
    gx[gx < _TAIL] = 0.0
    gy[np.abs(gy) < _TAIL] = 0.0
    return gy[..., :, None] * gx[..., None, :]


def flush_tiny(maps: np.ndarray) -> np.ndarray:
    """Set entries of magnitude below ``TINY`` to 0 in place and return the array.

    Network and rendered heatmaps can hold denormal floats in their tails; on x86 every arithmetic
    operation on a denormal is up to ~100 times slower, which made sampling 3 times slower here.
    """
    maps[np.abs(maps) < TINY] = 0.0
    return maps


def _flatten_for_sampling(maps: torch.Tensor, uv: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, tuple]:
    """Reshape (..., H, W) maps and (..., N, 2) points for grid_sample, sharing points across channels.

    The trailing leading axes where ``uv`` has size 1 become channels, so one set of interpolation
    weights serves every map of those axes (e.g. all joints of a view).
    """
    lead_h, lead_u = tuple(maps.shape[:-2]), tuple(uv.shape[:-2])
    lead = tuple(np.broadcast_shapes(lead_h, lead_u))
    lead_u = (1,) * (len(lead) - len(lead_u)) + lead_u
    split = len(lead)
    while split > 0 and lead_u[split - 1] == 1:
        split -= 1
    batch, channels = lead[:split], lead[split:]
    H, W = maps.shape[-2:]
    N = uv.shape[-2]
    nb, nc = int(np.prod(batch, dtype=np.int64)), int(np.prod(channels, dtype=np.int64))
    maps = maps.expand(lead + (H, W)).reshape(nb, nc, H, W)
    uv = uv.reshape(lead_u + (N, 2)).expand(batch + (1,) * len(channels) + (N, 2)).reshape(nb, 1, N, 2)
    return maps, uv, lead


def _catmull_rom_weights(t: np.ndarray) -> np.ndarray:
    """(...) fractions in [0, 1) -> (..., 4) weights of the taps at -1, 0, 1, 2 (cubic convolution, a = -0.5)."""
    t2, t3 = t * t, t * t * t
    return 0.5 * np.stack([-t3 + 2 * t2 - t, 3 * t3 - 5 * t2 + 2, -3 * t3 + 4 * t2 + t, t3 - t2], axis=-1)


def _sample_catmull_rom(maps: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
    """(nb, nc, H, W) maps at (nb, 1, N, 2) pixels -> (nb, nc, 1, N), zero outside the grid.

    In numpy: it serves the refinement passes' few points, where torch's per-op cost dominates.
    """
    import torch

    nb, nc, H, W = maps.shape
    N = uv.shape[2]
    points = uv[:, 0].numpy()  # (nb, N, 2)
    base = np.floor(points)
    frac = points - base
    idx = base.astype(np.int32)[..., None] + np.arange(-1, 3, dtype=np.int32)  # (nb, N, 2, 4)
    col, row = idx[..., 0, :], idx[..., 1, :]
    wx = _catmull_rom_weights(frac[..., 0]) * ((col >= 0) & (col < W))
    wy = _catmull_rom_weights(frac[..., 1]) * ((row >= 0) & (row < H))
    # Rows of the stacked (nb * nc * H, W) planes; nc > 1 (channels sharing points) adds plane offsets later.
    row = np.clip(row, 0, H - 1) + (np.arange(nb, dtype=np.int32) * (nc * H))[:, None, None]
    flat = (row[..., :, None] * W + np.clip(col, 0, W - 1)[..., None, :]).reshape(nb, 1, N * 16)
    if nc > 1:
        flat = flat + (np.arange(nc, dtype=np.int32) * (H * W))[None, :, None]
    gathered = np.take(maps.numpy().reshape(-1), flat).reshape(nb, nc, N, 16)
    weights = (wy[..., :, None] * wx[..., None, :]).reshape(nb, 1, N, 16).astype(gathered.dtype)
    return torch.from_numpy((gathered * weights).sum(axis=-1)[:, :, None, :])


def sample_torch(maps: torch.Tensor, uv: torch.Tensor, mode: str = "bilinear") -> torch.Tensor:
    """``sample_bilinear`` on tensors, for hot paths: finite points only, outside value 0.

    maps : (..., H, W) float tensor, H, W >= 2; uv : (..., N, 2) finite grid pixels, same dtype; the
    leading dims broadcast. mode : one of ``INTERPOLATIONS``. Returns (..., N).
    """
    flat_maps, flat_uv, lead = _flatten_for_sampling(maps, uv)
    return sample_flat(flat_maps, flat_uv.numpy(), mode)[:, :, 0, :].reshape(lead + (uv.shape[-2],))


def sample_flat(maps: torch.Tensor, points: np.ndarray, mode: str = "bilinear") -> torch.Tensor:
    """(nb, nc, H, W) maps at (nb, 1, N, 2) finite grid pixels -> (nb, nc, 1, N), zero outside the grid.

    The core of ``sample_torch``, for callers that lay out their maps once (``heatmap_views``): the
    points stay in numpy, whose per-call cost on these small arrays is a fraction of torch's.
    """
    import torch

    H, W = maps.shape[-2:]
    dtype = points.dtype
    # Farther than two pixels outside is 0 anyway; clamping keeps the float grid well-behaved.
    # Per coordinate through strided views: numpy ops along a trailing axis of 2 are slow.
    clamped = np.empty_like(points)
    for axis, size in ((0, W), (1, H)):
        np.clip(points[..., axis], dtype.type(-3.0), dtype.type(size + 2.0), out=clamped[..., axis])
    with torch.no_grad():
        if mode == "catmull_rom":
            return _sample_catmull_rom(maps, torch.from_numpy(clamped))
        for axis, size in ((0, W), (1, H)):  # pixels -> grid_sample's [-1, 1]
            view = clamped[..., axis]
            np.multiply(view, dtype.type(2.0 / (size - 1)), out=view)
            np.subtract(view, dtype.type(1.0), out=view)
        return torch.nn.functional.grid_sample(maps, torch.from_numpy(clamped), mode=mode, padding_mode="zeros",
                                               align_corners=True)


def sample_bilinear(heatmaps: np.ndarray, uv: np.ndarray, outside: float = 0.0, mode: str = "bilinear") -> np.ndarray:
    """Bilinear (or cubic) samples of heatmaps at sub-pixel points.

    The map is taken as extended by the constant ``outside`` beyond its border and interpolated
    everywhere: inside the pixel centres it is ordinary bilinear interpolation, within one pixel
    outside it blends towards ``outside`` (two pixels for the cubic modes), farther away it is ``outside``.
    The cubic modes (``INTERPOLATIONS``) can overshoot the map's range slightly.
    heatmaps : (..., H, W) with H, W >= 2; uv : (..., N, 2) grid pixels (u, v); the leading dims
    broadcast (e.g. maps (V, J, H, W) with points (V, 1, N, 2) samples every joint of a view at the
    same points, computing the weights once). mode : one of ``INTERPOLATIONS``.
    Returns (..., N) in the maps' float dtype (float32 for other dtypes); NaN where a point is NaN.
    Raises MvposeError on bad shapes or mode.
    """
    maps = np.asarray(heatmaps)
    if maps.dtype != np.float64:
        maps = maps.astype(np.float32, copy=False)
    points = np.asarray(uv, dtype=maps.dtype)
    if maps.ndim < 2 or points.ndim < 2 or points.shape[-1] != 2:
        raise MvposeError(
            f"sample_bilinear needs heatmaps (..., H, W) and uv (..., N, 2), got {maps.shape} and {points.shape}"
        )
    if mode not in INTERPOLATIONS:
        raise MvposeError(f"argument 'mode' must be one of {INTERPOLATIONS}, got {mode!r}")
    H, W = maps.shape[-2:]
    if H < 2 or W < 2:
        raise MvposeError(f"heatmaps must be at least 2x2 pixels to sample, got {W}x{H}")
    try:
        np.broadcast_shapes(maps.shape[:-2], points.shape[:-2])
    except ValueError as exc:
        raise MvposeError(
            f"heatmaps leading shape {maps.shape[:-2]} does not broadcast with uv leading shape {points.shape[:-2]}"
        ) from exc
    import torch

    missing = ~np.all(np.isfinite(points), axis=-1)
    tmaps = torch.from_numpy(np.ascontiguousarray(maps))
    if outside != 0.0:
        tmaps = tmaps - outside
    values = sample_torch(tmaps, torch.from_numpy(np.nan_to_num(points)), mode).numpy()
    if outside != 0.0:
        values = values + np.asarray(outside, dtype=values.dtype)
    if np.any(missing):
        values = np.where(np.broadcast_to(missing, values.shape), np.nan, values)
    return values


def _refine_offsets(left: np.ndarray, centre: np.ndarray, right: np.ndarray, method: str) -> np.ndarray:
    """Sub-pixel offset in [-0.5, 0.5] from a peak value and its two neighbours (NaN neighbour: 0)."""
    if method == "none":
        return np.zeros_like(centre)
    has = np.isfinite(left) & np.isfinite(right)
    left, right = np.where(has, left, centre), np.where(has, right, centre)
    if method == "quarter":
        return 0.25 * np.sign(right - left)

    def parabola(lv: np.ndarray, cv: np.ndarray, rv: np.ndarray) -> np.ndarray:
        curvature = lv - 2.0 * cv + rv
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(curvature < 0, 0.5 * (lv - rv) / curvature, 0.0)
        return np.clip(step, -0.5, 0.5)

    offset = parabola(left, centre, right)
    if method == "gaussian":
        positive = (left > 0) & (centre > 0) & (right > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            logs = [np.log(np.where(positive, x, 1.0)) for x in (left, centre, right)]
        offset = np.where(positive, parabola(*logs), offset)
    return offset


def argmax_subpixel(heatmaps: np.ndarray, method: str = "gaussian") -> tuple[np.ndarray, np.ndarray]:
    """Peak of each map with sub-pixel refinement along u and v separately (see ``SUBPIXEL_METHODS``).

    heatmaps : (..., H, W); NaN values are ignored. Returns (uv (..., 2) grid pixels, peak (...) the
    maximum value). A map whose maximum is not > 0 (all zero, all NaN) gives NaN uv and peak 0 (NaN
    maps) or its maximum. Raises MvposeError on a bad shape or method.
    """
    if method not in SUBPIXEL_METHODS:
        raise MvposeError(f"argument 'method' must be one of {SUBPIXEL_METHODS}, got {method!r}")
    maps = np.asarray(heatmaps)
    if not np.issubdtype(maps.dtype, np.floating):
        maps = maps.astype(np.float64)
    if maps.ndim < 2 or maps.shape[-1] < 1 or maps.shape[-2] < 1:
        raise MvposeError(f"argument 'heatmaps' must have shape (..., H, W), got {maps.shape}")
    H, W = maps.shape[-2:]
    flat = maps.reshape(maps.shape[:-2] + (H * W,))
    if not np.isfinite(flat).all():  # the argmax of a float map ignores nothing: NaN and inf must go
        flat = np.where(np.isfinite(flat), flat, -np.inf)
    index = np.argmax(flat, axis=-1)
    row, col = np.divmod(index, W)
    # The peak and its 4 neighbours in one gather: centre, left, right, up, down.
    rows = row[..., None] + np.array([0, 0, 0, -1, 1])
    cols = col[..., None] + np.array([0, -1, 1, 0, 0])
    inside = (rows >= 0) & (rows < H) & (cols >= 0) & (cols < W)
    taps = np.take_along_axis(flat, np.clip(rows, 0, H - 1) * W + np.clip(cols, 0, W - 1), axis=-1)
    taps = taps.astype(np.float64)  # float32 maps: the offsets are computed in float64 as before
    peak = taps[..., 0]
    taps = np.where(inside & np.isfinite(taps), taps, np.nan)
    with np.errstate(invalid="ignore"):  # all-NaN maps: -inf peaks, discarded below
        # u and v at once: (..., 2) left / right neighbours around the same centre.
        offsets = _refine_offsets(taps[..., [1, 3]], np.stack([peak, peak], axis=-1), taps[..., [2, 4]], method)
    uv = np.stack([col, row], axis=-1) + offsets
    found = np.isfinite(peak) & (peak > 0)
    uv = np.where(found[..., None], uv, np.nan)
    return uv, np.where(np.isfinite(peak), peak, 0.0)


# ------------------------------------------------------------------------------------------ affines
def _as_affine(A: object, name: str = "A") -> np.ndarray:
    array = np.asarray(A, dtype=np.float64)
    if array.ndim < 2 or array.shape[-2:] != (2, 3):
        raise MvposeError(f"affine '{name}' must have shape (..., 2, 3), got {array.shape}")
    return array


def apply_affine(A: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Map points through affines: ``A[..., :, :2] @ p + A[..., :, 2]``.

    A : (..., 2, 3); uv : (..., N, 2), N points per affine (pass (..., 1, 2) for one point each);
    the leading dims broadcast. Returns (..., N, 2); NaN stays NaN.
    """
    A = _as_affine(A)
    pts = np.asarray(uv, dtype=np.float64)
    if pts.ndim < 2 or pts.shape[-1] != 2:
        raise MvposeError(f"argument 'uv' must have shape (..., N, 2), got {pts.shape}")
    return pts @ np.swapaxes(A[..., :, :2], -1, -2) + A[..., None, :, 2]


def invert_affine(A: np.ndarray) -> np.ndarray:
    """Inverse of (..., 2, 3) affines. Raises MvposeError when one is singular."""
    A = _as_affine(A)
    M = A[..., :, :2]
    det = M[..., 0, 0] * M[..., 1, 1] - M[..., 0, 1] * M[..., 1, 0]
    if not np.all(np.isfinite(det)) or np.any(np.abs(det) < 1e-12):
        raise MvposeError("affine map is singular or not finite and cannot be inverted")
    inv = np.linalg.inv(M)
    return np.concatenate([inv, -(inv @ A[..., :, 2:])], axis=-1)


def compose_affine(outer: np.ndarray, inner: np.ndarray) -> np.ndarray:
    """(..., 2, 3) affine applying ``inner`` first, then ``outer``."""
    outer, inner = _as_affine(outer, "outer"), _as_affine(inner, "inner")
    M = outer[..., :, :2] @ inner[..., :, :2]
    b = (outer[..., :, :2] @ inner[..., :, 2:]) + outer[..., :, 2:]
    return np.concatenate([M, b], axis=-1)


def crop_affine(center: np.ndarray, size: np.ndarray | float, out_size: tuple[int, int]) -> np.ndarray:
    """Image -> crop affine: the box of ``size`` (side, or (w, h)) centred at ``center`` fills the crop.

    center : (..., 2) box centre, image pixels; size : (...) or (..., 2) box width/height in image
    pixels (> 0); out_size : (width, height) of the crop grid. The box edges map to the crop's outer
    pixel edges (-0.5 and out - 0.5). Returns (..., 2, 3).
    """
    out_w, out_h = _grid_size(*out_size)
    c = np.asarray(center, dtype=np.float64)
    if c.ndim < 1 or c.shape[-1] != 2:
        raise MvposeError(f"argument 'center' must have shape (..., 2), got {c.shape}")
    s = np.asarray(size, dtype=np.float64)
    s = np.stack([s, s], axis=-1) if s.ndim < c.ndim or s.shape[-1:] != (2,) else s
    s = np.broadcast_to(s, c.shape)
    if not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise MvposeError("argument 'size' of a crop must be positive and finite")
    scale = np.array([out_w, out_h], dtype=np.float64) / s  # (..., 2)
    offset = -0.5 - (c - 0.5 * s) * scale
    A = np.zeros(c.shape[:-1] + (2, 3))
    A[..., 0, 0], A[..., 1, 1] = scale[..., 0], scale[..., 1]
    A[..., :, 2] = offset
    return A


def resize_affine(src_size: tuple[int, int], dst_size: tuple[int, int]) -> np.ndarray:
    """(2, 3) affine from a (width, height) grid to a resized one covering the same extent."""
    sw, sh = _grid_size(*src_size)
    dw, dh = _grid_size(*dst_size)
    return crop_affine(np.array([sw / 2.0 - 0.5, sh / 2.0 - 0.5]), np.array([sw, sh], float), (dw, dh))


def heatmap_affine(input_size: tuple[int, int], heatmap_size: tuple[int, int],
                   crop: np.ndarray | None = None) -> np.ndarray:
    """Image -> heatmap affine: the input grid resized to the heatmap grid, after an optional crop.

    input_size : (width, height) of the grid the heatmaps cover: the image itself, or the network's
    input crop when ``crop`` is given; heatmap_size : (width, height) of the heatmaps.
    crop : optional (..., 2, 3) image -> input-crop affine (e.g. ``crop_affine``).
    Returns (..., 2, 3) image -> heatmap pixels.
    """
    resize = resize_affine(input_size, heatmap_size)
    return resize if crop is None else compose_affine(resize, crop)
