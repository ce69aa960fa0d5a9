"""Learned cross-view fusion: shapes, a hand computation, combination weights, precision, sparse == masked dense."""

import pytest
import torch

from mvpose_ros.core.fusion.fusion_layer import (
    CrossViewFusion,
    SparseCrossViewFusion,
    ViewCombination,
    module_bytes,
    view_pairs,
)
from mvpose_ros.errors import MvposeError


def _random_layer(V, size=(4, 5), seed=0, **kwargs):
    torch.manual_seed(seed)
    layer = CrossViewFusion(V, size, init="normal", init_std=0.1, **kwargs)
    return layer


def test_pairs_follow_the_official_order():
    assert view_pairs(3) == [(0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)]
    assert len(view_pairs(5)) == 20


@pytest.mark.parametrize("V", [2, 3, 4])
def test_shapes_for_any_number_of_views(V):
    layer = _random_layer(V)
    x = torch.randn(2, V, 3, 4, 5)
    assert layer.weight.shape == (V * (V - 1), 20, 20)
    assert layer.warp(x).shape == (2, V, V - 1, 3, 4, 5)
    assert layer(x).shape == x.shape


def test_fused_output_equals_a_hand_computation():
    # 2 views, 1x2 heatmaps, 1 joint: W_(0<-1) and W_(1<-0) written out.
    layer = CrossViewFusion(2, (1, 2), self_weight=0.5, other_weight=0.25)
    with torch.no_grad():
        layer.weight[0] = torch.tensor([[1.0, 2.0], [3.0, 4.0]])  # target 0, source 1
        layer.weight[1] = torch.tensor([[0.0, 1.0], [1.0, 0.0]])  # target 1, source 0 (swap pixels)
    x = torch.tensor([[[[[1.0, 2.0]]], [[[10.0, 20.0]]]]])  # (B=1, V=2, J=1, 1, 2)
    fused = layer(x)[0, :, 0, 0]
    # view 0: 0.5 * [1, 2] + 0.25 * ([10, 20] @ [[1, 2], [3, 4]] = [70, 100])
    assert torch.allclose(fused[0], torch.tensor([0.5 + 17.5, 1.0 + 25.0]))
    # view 1: 0.5 * [10, 20] + 0.25 * [2, 1]
    assert torch.allclose(fused[1], torch.tensor([5.5, 10.25]))


def test_every_joint_shares_the_pair_matrix_and_matches_a_loop():
    layer = _random_layer(3)
    x = torch.randn(2, 3, 4, 4, 5)
    warped = layer.warp(x)
    for k, (u, v) in enumerate(layer.pairs):
        slot = [s for s in range(3) if s != u].index(v)
        expected = x[:, v].reshape(2, 4, 20) @ layer.weight[k]
        assert torch.allclose(warped[:, u, slot].reshape(2, 4, 20), expected, atol=1e-5)


def test_default_weights_generalize_the_official_ones():
    assert ViewCombination(4).mix.tolist()[0] == pytest.approx([0.4, 0.2, 0.2, 0.2])
    assert ViewCombination(3).mix.tolist()[1] == pytest.approx([0.4, 0.3, 0.3])
    assert ViewCombination(4, self_weight=1.0, other_weight=1.0).mix.sum().item() == 16


def test_learned_combination_gets_gradients():
    layer = _random_layer(3, combination="learned")
    assert isinstance(layer.combination.mix, torch.nn.Parameter)
    layer(torch.randn(1, 3, 2, 4, 5)).square().sum().backward()
    assert layer.combination.mix.grad is not None and layer.combination.mix.grad.abs().sum() > 0
    assert layer.weight.grad.abs().sum() > 0


def test_zero_init_starts_as_scaled_own_heatmap():
    layer = CrossViewFusion(4, (3, 3))
    x = torch.rand(1, 4, 2, 3, 3)
    assert torch.allclose(layer(x), 0.4 * x)


@pytest.mark.parametrize("dtype", ["float16", "bfloat16"])
def test_reduced_precision_storage_is_close_to_float32(dtype):
    full = _random_layer(4, size=(8, 8))
    half = CrossViewFusion(4, (8, 8), dtype=dtype)
    with torch.no_grad():
        half.weight.copy_(full.weight)
    assert module_bytes(half) * 2 == pytest.approx(module_bytes(full), rel=0.01)
    x = torch.rand(2, 4, 3, 8, 8)
    ref, low = full(x), half(x)
    assert low.dtype == torch.float32
    assert torch.allclose(low, ref, atol=0.05 * ref.abs().max().item())


def test_sparse_equals_dense_with_the_mask_applied():
    dense = _random_layer(3, size=(4, 5), combination="learned")
    with torch.no_grad():
        dense.combination.mix.add_(torch.randn(3, 3) * 0.1)
    mask = torch.rand(dense.weight.shape, generator=torch.Generator().manual_seed(1)) < 0.3
    sparse = SparseCrossViewFusion.from_dense(dense, mask)
    assert sparse.nnz == int(mask.sum())
    assert torch.equal(sparse.to_dense(), dense.weight.detach() * mask)
    masked = CrossViewFusion(3, (4, 5), combination="learned")
    masked.load_state_dict(dense.state_dict())
    with torch.no_grad():
        masked.weight.mul_(mask)
    x = torch.randn(2, 3, 2, 4, 5, requires_grad=True)
    out_sparse, out_dense = sparse(x), masked(x)
    assert torch.allclose(out_sparse, out_dense, atol=1e-5)
    grad_out = torch.randn_like(out_dense)
    gx_sparse, = torch.autograd.grad(out_sparse, x, grad_out, retain_graph=True)
    gx_dense, = torch.autograd.grad(out_dense, x, grad_out, retain_graph=True)
    assert torch.allclose(gx_sparse, gx_dense, atol=1e-5)
    out_sparse.backward(grad_out)
    out_dense.backward(grad_out)
    # the sparse values' gradient is the dense gradient at the kept positions
    sparse_grad = SparseCrossViewFusion.from_dense(dense, mask)
    with torch.no_grad():
        sparse_grad.values.copy_(sparse.values.grad)
    assert torch.allclose(sparse_grad.to_dense(), masked.weight.grad * mask, atol=1e-5)


def test_bad_inputs_raise_clear_errors():
    layer = CrossViewFusion(3, (4, 4))
    with pytest.raises(MvposeError, match=r"\(B, 3, J, 4, 4\)"):
        layer(torch.zeros(1, 2, 1, 4, 4))
    with pytest.raises(MvposeError, match="num_views"):
        CrossViewFusion(1, (4, 4))
    with pytest.raises(MvposeError, match="dtype"):
        CrossViewFusion(2, (4, 4), dtype="float8")
    with pytest.raises(MvposeError, match="combination"):
        CrossViewFusion(2, (4, 4), combination="attention")
