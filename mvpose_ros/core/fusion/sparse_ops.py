"""Sparse (CSR) matrix times dense matrix with gradients for both the values and the dense input.

torch's own CSR backward is slow on CPU (seconds for millions of non-zeros), so the backward pass
here uses ``sampled_addmm`` for the values and a cached transposed structure for the dense input.
Indices are stored as int32 to halve their memory.
"""

from __future__ import annotations

import warnings

import torch

__all__ = ["csr_structure", "csr_matmul"]


def csr_structure(rows: torch.Tensor, cols: torch.Tensor, num_rows: int) -> tuple[torch.Tensor, ...]:
    """CSR layout of the non-zeros at (rows, cols), each (nnz,) int.

    Returns (crow (num_rows + 1,) int32, col (nnz,) int32, order (nnz,) int64): ``values[order]``
    puts values given in input order into CSR order. Duplicate positions are not merged.
    """
    rows, cols = rows.long(), cols.long()
    num_cols = int(cols.max()) + 1 if cols.numel() else 1
    keys = rows * num_cols + cols
    if keys.numel() < 2 or bool((keys[1:] >= keys[:-1]).all()):
        order = torch.arange(keys.numel(), device=keys.device)  # already in CSR order (usual): no sort
    else:
        order = torch.argsort(keys, stable=True)
    counts = torch.bincount(rows, minlength=num_rows)
    crow = torch.zeros(num_rows + 1, dtype=torch.int64, device=rows.device)
    crow[1:] = torch.cumsum(counts, 0)
    return crow.int(), cols[order].int(), order


def _csr(crow: torch.Tensor, col: torch.Tensor, values: torch.Tensor, shape: tuple[int, int]) -> torch.Tensor:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "CSR support is in beta state"
        return torch.sparse_csr_tensor(crow, col, values, shape, check_invariants=False)


def _transposed(crow: torch.Tensor, col: torch.Tensor, shape: tuple[int, int], cache: dict) -> tuple:
    """(crow_t, col_t, perm) of the transpose; values_t = values[perm]. Cached in ``cache``."""
    key = (crow.data_ptr(), col.data_ptr(), col.numel(), shape)
    if cache.get("key") != key:
        all_rows = torch.arange(shape[0], dtype=torch.int64, device=crow.device)
        rows = torch.repeat_interleave(all_rows, crow.long().diff())
        crow_t, col_t, perm = csr_structure(col.long(), rows, shape[1])
        cache.clear()
        cache.update(key=key, value=(crow_t, col_t, perm))
    return cache["value"]


class _CsrMatmul(torch.autograd.Function):
    @staticmethod
    def forward(ctx, values, dense, crow, col, shape, cache):  # noqa: D102
        ctx.save_for_backward(values, dense, crow, col)
        ctx.shape, ctx.cache = shape, cache
        return _csr(crow, col, values, shape) @ dense

    @staticmethod
    def backward(ctx, grad_out):  # noqa: D102
        values, dense, crow, col = ctx.saved_tensors
        grad_values = grad_dense = None
        if ctx.needs_input_grad[0]:
            pattern = _csr(crow, col, torch.zeros_like(values), ctx.shape)
            grad_values = torch.sparse.sampled_addmm(pattern, grad_out.contiguous(), dense.T, beta=0.0).values()
        if ctx.needs_input_grad[1]:
            crow_t, col_t, perm = _transposed(crow, col, ctx.shape, ctx.cache)
            shape_t = (ctx.shape[1], ctx.shape[0])
            grad_dense = _csr(crow_t, col_t, values[perm], shape_t) @ grad_out
        return grad_values, grad_dense, None, None, None, None


def csr_matmul(
    values: torch.Tensor, dense: torch.Tensor, crow: torch.Tensor, col: torch.Tensor,
    shape: tuple[int, int], cache: dict | None = None,
) -> torch.Tensor:
    """S @ dense for S (R, C) given in CSR form by (crow, col, values); dense (C, N) -> (R, N).

    Computed in float32 (CPU sparse kernels have no fp16/bf16); the result has dense's dtype.
    ``cache`` (a dict the caller keeps) stores the transposed structure between backward passes.
    """
    out = _CsrMatmul.apply(values.float(), dense.float(), crow, col, tuple(shape), {} if cache is None else cache)
    return out.to(dense.dtype)
