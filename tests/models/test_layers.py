import os

import pytest
import torch

import bagreg.models.layers as L


@pytest.fixture(params=["compiled", "torch"])
def backend(request, monkeypatch):
    """Runs a test with the compiled gather-max kernel and with the torch fallback."""
    monkeypatch.setattr(L, "_EXT_TRIED", False)
    monkeypatch.setattr(L, "_EXT", None)
    monkeypatch.setenv("BAGREG_NO_EXT", "1" if request.param == "torch" else "0")
    if request.param == "compiled" and L._extension() is None:
        pytest.skip("the gather-max extension cannot be built here")
    yield request.param
    monkeypatch.setattr(L, "_EXT_TRIED", False)
    monkeypatch.setattr(L, "_EXT", None)
    os.environ.pop("BAGREG_NO_EXT", None)


def test_gather_max_matches_reference_values_and_gradients(backend):
    torch.manual_seed(0)
    x = torch.randn(3, 200, 3)
    idx = L.knn_graph(x, 10)
    f = torch.randn(3, 200, 24, dtype=torch.float64, requires_grad=True)
    g = torch.randn(3, 200, 24, dtype=torch.float64)
    out = L.gather_max(f, idx)
    (gf,) = torch.autograd.grad(out, f, g)
    ref = L.gather_max_reference(f, idx)
    (gr,) = torch.autograd.grad(ref, f, g)
    torch.testing.assert_close(out, ref)
    torch.testing.assert_close(gf, gr)


def test_gather_max_bf16(backend):
    f = torch.randn(2, 64, 16).bfloat16()
    idx = L.knn_graph(torch.randn(2, 64, 3), 8)
    torch.testing.assert_close(L.gather_max(f, idx), L.gather_max_reference(f, idx))


def test_knn_graph_includes_self_and_matches_cdist():
    x = torch.randn(2, 100, 3)
    idx = L.knn_graph(x, 5)
    assert (idx[..., 0] == torch.arange(100)).all()
    ref = torch.cdist(x, x).topk(5, largest=False).indices
    assert (idx.sort(-1).values == ref.sort(-1).values).all()


def test_edgeconv_equals_the_explicit_edge_formula():
    torch.manual_seed(1)
    conv = L.EdgeConv(3, 8).double()
    x = torch.randn(2, 50, 3, dtype=torch.float64)
    idx = L.knn_graph(x, 6)
    W1 = conv.neighbour.weight
    W2 = conv.centre.weight + W1  # centre holds W2 - W1
    xj = torch.gather(x[:, None].expand(2, 50, 50, 3), 2, idx[..., None].expand(2, 50, 6, 3))
    xi = x[:, :, None].expand_as(xj)
    edge = torch.cat([xj - xi, xi], -1) @ torch.cat([W1, W2], 1).T + conv.centre.bias
    ref = conv.act(conv.norm(edge.max(dim=2).values))  # max_j W [x_j - x_i, x_i]
    torch.testing.assert_close(conv(x, idx), ref)


def test_attention_is_identity_at_initialisation():
    f = torch.randn(2, 40, 16)
    torch.testing.assert_close(L.ChannelAttention()(f), f)
    s = L.SpatialAttention(16, 4)
    torch.testing.assert_close(s(f), s.f1(f))  # eq. 18 with beta = 0: the F1 residual
    keys = L.farthest_point_indices(torch.randn(2, 40, 3), 8)
    torch.testing.assert_close(s(f, keys), s.f1(f))


def test_attention_uses_its_weights_once_trained():
    f = torch.randn(2, 40, 16)
    c = L.ChannelAttention()
    c.omega.data.fill_(1.0)
    theta = torch.softmax(f.transpose(1, 2) @ f / 40**0.5, dim=1)
    torch.testing.assert_close(c(f), f @ theta + f)
    # the paper's form (eq. 14-18): the query is F1 itself, F2 full width, scaled by 1/sqrt(C)
    s = L.SpatialAttention(16, 4)
    s.beta.data.fill_(1.0)
    alpha = torch.softmax(s.f1(f) @ s.key(f).transpose(1, 2) / 4.0, dim=-1)
    torch.testing.assert_close(s(f), alpha @ s.value(f) + s.f1(f))
    # the narrow form of the weights shipped before it: a separate query of width 4
    n = L.SpatialAttention(16, 4, "narrow")
    n.beta.data.fill_(1.0)
    alpha = torch.softmax(n.query(f) @ n.key(f).transpose(1, 2) / 2.0, dim=-1)
    torch.testing.assert_close(n(f), alpha @ n.value(f) + n.f1(f))


def test_farthest_point_indices_invariance():
    x = torch.randn(1, 300, 3)
    idx = L.farthest_point_indices(x, 20)
    assert len(set(idx[0].tolist())) == 20
    perm = torch.randperm(300)
    idx_p = L.farthest_point_indices(x[:, perm], 20)
    assert set(perm[idx_p[0]].tolist()) == set(idx[0].tolist())  # order of points
    R = torch.linalg.qr(torch.randn(3, 3))[0]
    moved = x @ R.T + torch.tensor([1.0, -2.0, 0.5])
    assert set(L.farthest_point_indices(moved, 20)[0].tolist()) == set(idx[0].tolist())


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16, torch.float64])
def test_gather_max_ties_go_to_the_first_neighbour_and_no_grad_values_match(dtype):
    """The compiled kernel's argmax (two passes: the max, then the first neighbour equal to
    it) is the torch fallback's on features full of ties, and its values-only path (taken
    without gradients) gives the reference's values."""
    if L._extension() is None:
        pytest.skip("the gather-max extension cannot be built here")
    torch.manual_seed(1)
    f = (torch.randint(-3, 4, (2, 300, 40)).float() / 2).to(dtype)  # 7 values: many ties
    idx = torch.randint(0, 300, (2, 300, 12))
    offs = (idx + torch.arange(2)[:, None, None] * 300).reshape(-1, 12)
    val, arg = L._extension().forward(f.reshape(-1, 40), offs)
    val_t, arg_t = L._forward_torch(f.reshape(-1, 40), offs)
    assert torch.equal(val, val_t) and torch.equal(arg, arg_t)
    with torch.no_grad():
        assert torch.equal(L.gather_max(f, idx), L.gather_max_reference(f, idx))
