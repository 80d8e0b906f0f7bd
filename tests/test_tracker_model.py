"""Model pieces: linear attention, identity initialisation, OCL token, overfitting."""

import math

import pytest
import torch
import torch.nn.functional as F

from tracker.attention import EncoderLayer, linear_attention, quadratic_attention
from tracker.model import (
    TransformerTracker,
    cell_centres,
    coarse_decision,
    coarse_log_prob,
    sample_map,
)
from tracker.train import coarse_losses, soft_cell_targets


def test_linear_attention_equals_quadratic_form():
    g = torch.Generator().manual_seed(0)
    q, k, v = (torch.randn(2, n, 4, 8, generator=g) for n in (5, 7, 7))
    assert torch.allclose(linear_attention(q, k, v), quadratic_attention(q, k, v), atol=1e-5)


def test_encoder_layer_identity_init():
    layer = EncoderLayer(16, 4, identity_init=True)
    x, s = torch.randn(1, 5, 16), torch.randn(1, 9, 16)
    assert torch.equal(layer(x, s), x)


def test_sample_map_hits_cell_centres():
    fmap = torch.arange(12.0).view(1, 1, 3, 4)
    pts = cell_centres(3, 4)[None]
    assert torch.allclose(sample_map(fmap, pts, 8)[0, :, 0], torch.arange(12.0), atol=1e-5)


def test_identity_init_scores_by_cosine_similarity():
    torch.manual_seed(0)
    model = TransformerTracker({"num_layers": 2}).eval()
    f1, f2 = torch.randn(1, 64, 4, 5), torch.randn(1, 64, 4, 5)
    pts = cell_centres(4, 5)[None]
    with torch.no_grad():
        out = model.forward_coarse(f1, pts, f2)
    d1 = F.normalize(f1, dim=1).flatten(2)[0].T
    d2 = F.normalize(f2, dim=1).flatten(2)[0].T
    cos = d1 @ d2.T / 0.05
    expected = torch.log_softmax(torch.cat([cos, torch.zeros(20, 1)], 1), 1)
    # OCL column differs (its token is a small random vector); the cell scores match.
    got = out["log_prob"][0]
    assert torch.allclose(
        got[:, :-1] - got[:, :-1].logsumexp(1, keepdim=True),
        expected[:, :-1] - expected[:, :-1].logsumexp(1, keepdim=True),
        atol=1e-4,
    )


def test_points_land_on_their_cell_and_share_cells():
    model = TransformerTracker().eval()
    f = torch.randn(1, 64, 4, 6)
    pts = torch.tensor([[[19.5, 11.5], [19.5, 11.5], [3.5, 3.5]]])  # two queries, one cell
    with torch.no_grad():
        out = model.forward_coarse(f, pts, f)
    assert torch.allclose(out["coarse"][0, 0], out["coarse"][0, 1])
    assert (out["coarse"][0] - pts[0]).norm(dim=-1).max() < 4.0
    assert not out["is_ocl"].any()


def test_ocl_token_wins_for_point_without_counterpart():
    torch.manual_seed(1)
    model = TransformerTracker().eval()
    with torch.no_grad():
        model.coarse.ocl_bias.fill_(10.0)  # a trained threshold: OCL beats cosine < ~0.5
    basis = torch.eye(64)
    f1 = basis[:12].T.reshape(1, 64, 3, 4).clone()
    f2 = f1.clone()
    f2[0, :, 1, 2] = basis[40]  # the content of cell 6 of image 1 is nowhere in image 2
    pts = cell_centres(3, 4)[None]
    with torch.no_grad():
        out = model.forward_coarse(f1, pts, f2)
    assert out["is_ocl"][0, 6]
    assert out["is_ocl"][0].sum() == 1
    others = torch.arange(12) != 6
    assert torch.allclose(out["coarse"][0, others], pts[0, others], atol=1.0)


def test_coarse_soft_argmax_is_weighted_mean_of_3x3():
    prob = torch.zeros(1, 1, 12)  # 3 x 4 grid
    prob[0, 0, 5] = 0.6  # cell (1, 1)
    prob[0, 0, 6] = 0.4  # cell (1, 2)
    out = coarse_decision(prob.log(), torch.full((1, 1), -math.inf), 3, 4)
    assert torch.allclose(out["coarse"][0, 0], torch.tensor([11.5 + 0.4 * 8, 11.5]))
    assert math.isclose(float(out["confidence"]), 1.0, rel_tol=1e-6)
    assert float(out["p_ocl"]) == 0.0 and not out["is_ocl"].any()


def reference_decision(log_prob: torch.Tensor, h: int, w: int) -> dict[str, torch.Tensor]:
    """The decision computed from the full probability matrix (the pre-inference-head code)."""
    prob = log_prob.exp()
    cells = prob[..., :-1]
    best = cells.argmax(dim=-1)
    by, bx = best // w, best % w
    d = torch.tensor([-1, 0, 1])
    ny = (by[..., None, None] + d[:, None]).expand(*best.shape, 3, 3)
    nx = (bx[..., None, None] + d[None, :]).expand(*best.shape, 3, 3)
    valid = (ny >= 0) & (ny < h) & (nx >= 0) & (nx < w)
    idx = (ny.clamp(0, h - 1) * w + nx.clamp(0, w - 1)).flatten(-2)
    wgt = cells.gather(-1, idx) * valid.flatten(-2)
    mass = wgt.sum(-1)
    centres = torch.stack([nx, ny], -1).flatten(-3, -2).float() * 8 + 3.5
    pos = (wgt[..., None] * centres).sum(-2) / mass.clamp_min(1e-12)[..., None]
    is_ocl = prob[..., -1] >= cells.max(dim=-1).values
    return {"coarse": pos, "confidence": mass, "p_ocl": prob[..., -1], "is_ocl": is_ocl}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_inference_head_equals_the_full_softmax(seed):
    g = torch.Generator().manual_seed(seed)
    h, w = 6, 9
    cells = torch.randn(2, 40, h * w, generator=g) * 8  # logits of a trained temperature
    cells[0, :5, 10] += 30  # confident queries, one on the border cell 0
    cells[0, 5, 0] += 30
    ocl = torch.randn(2, 40, generator=g) * 8
    ocl[1, :10] += 40  # queries whose OCL token wins
    got = coarse_decision(cells, ocl, h, w)
    ref = reference_decision(coarse_log_prob(cells, ocl), h, w)
    assert torch.allclose(got["coarse"], ref["coarse"], atol=1e-4)  # px
    assert torch.allclose(got["confidence"], ref["confidence"], atol=1e-5)
    assert torch.allclose(got["p_ocl"], ref["p_ocl"], atol=1e-5)
    assert torch.equal(got["is_ocl"], ref["is_ocl"]) and got["is_ocl"][1, :10].all()


def test_inference_head_gradients_equal_the_full_softmax():
    """Training backpropagates the position loss through the head: same gradients."""
    g = torch.Generator().manual_seed(3)
    cells = (torch.randn(1, 20, 24, generator=g) * 5).requires_grad_()
    ocl = (torch.randn(1, 20, generator=g) * 5).requires_grad_()
    grads = []
    for fn in (
        lambda: coarse_decision(cells, ocl, 4, 6),
        lambda: reference_decision(coarse_log_prob(cells, ocl), 4, 6),
    ):
        out = fn()
        loss = out["coarse"].sum() + 10 * out["confidence"].sum() + out["p_ocl"].sum()
        grads.append(torch.autograd.grad(loss, (cells, ocl)))
    for a, b in zip(*grads, strict=True):
        assert torch.allclose(a, b, atol=1e-5)


def test_match_coarse_with_and_without_log_prob_agree():
    torch.manual_seed(0)
    model = TransformerTracker({"identity_init": False}).eval()
    f1, f2 = torch.randn(1, 64, 5, 7), torch.randn(1, 64, 5, 7)
    pts = torch.rand(1, 300, 2) * 40  # several query blocks of the coarse head
    with torch.no_grad():
        train = model.forward_coarse(f1, pts, f2)
        infer = model.match_coarse(F.normalize(f1, dim=1), pts, F.normalize(f2, dim=1))
    assert "log_prob" not in infer and train["log_prob"].shape == (1, 300, 36)
    ref = reference_decision(train["log_prob"], 5, 7)
    for key in ("coarse", "confidence", "p_ocl"):
        assert torch.allclose(infer[key], ref[key], atol=1e-4), key
        assert torch.equal(infer[key], train[key]), key
    assert torch.equal(infer["is_ocl"], ref["is_ocl"])
    with torch.no_grad():  # image-2 tokens made once per frame give the same result
        u1, u2 = F.normalize(f1, dim=1), F.normalize(f2, dim=1)
        cached = model.match_coarse(u1, pts, u2, tokens2=model.image_tokens(u2))
    for key in ("coarse", "confidence", "p_ocl", "is_ocl", "query_token"):
        assert torch.equal(cached[key], infer[key]), key


def test_soft_targets_interpolate_the_true_position():
    pts = torch.tensor([[[13.0, 20.0], [3.5, 3.5], [0.0, 0.0]]])
    idx, w = soft_cell_targets(pts, 4, 5)
    assert torch.allclose(w.sum(-1), torch.ones(1, 3))
    centres = cell_centres(4, 5)
    mean = (centres[idx] * w[..., None]).sum(-2)
    assert torch.allclose(mean[0, :2], pts[0, :2], atol=1e-4)


@pytest.fixture
def one_thread():
    """Two torch threads are up to 10x slower on a loaded 2-core CPU; restore afterwards."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_tiny_model_overfits_a_batch(one_thread):
    torch.manual_seed(0)
    model = TransformerTracker(
        {"d_model": 32, "num_heads": 2, "num_layers": 1, "identity_init": False}
    )
    f1 = torch.randn(2, 64, 4, 4)
    f2 = torch.randn(2, 64, 4, 4)
    p1 = torch.rand(2, 16, 2) * 31
    p2 = torch.rand(2, 16, 2) * 31
    visible = torch.rand(2, 16) > 0.25
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(60):
        out = model.forward_coarse(f1, p1, f2)
        loss = coarse_losses(out, p2, visible, 4, 4, 1.0, 0.1)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.3 * losses[0]


def test_fine_stage_shapes_and_gradients():
    model = TransformerTracker()
    f1, f2 = torch.randn(2, 64, 4, 4), torch.randn(2, 64, 4, 4)
    fi1, fi2 = torch.randn(2, 24, 8, 8), torch.randn(2, 24, 8, 8)
    p1 = torch.rand(2, 5, 2) * 31
    out = model(f1, p1, f2, fi1, fi2)
    assert out["fine"].shape == (2, 5, 2)
    assert ((out["fine"] - out["coarse"]).abs() <= model.conf["fine_radius"] + 1e-4).all()
    out["fine"].sum().backward()
    assert model.fine.proj_fine.weight.grad is not None


def test_search_window_keeps_each_match_near_its_centre():
    """With a search centre, the coarse match is a cell within the radius (or OCL); a NaN
    centre searches the whole image, as without one."""
    torch.manual_seed(0)
    model = TransformerTracker({"num_layers": 2}).eval()
    f = F.normalize(torch.randn(1, 64, 6, 8), dim=1)
    pts = cell_centres(6, 8)[None]
    with torch.no_grad():
        free = model.match_coarse(f, pts, f)
        centres = pts + torch.tensor([24.0, 8.0])  # 3 cells right, 1 down of each truth
        near = model.match_coarse(f, pts, f, search=(centres, 12.0))
        nan = model.match_coarse(f, pts, f, search=(torch.full_like(pts, float("nan")), 12.0))
    assert torch.allclose(free["coarse"], pts, atol=0.5)  # same image: its own cell wins
    dist = (near["coarse"] - centres).norm(dim=-1)
    assert bool(((dist <= 12.0 + 1e-4) | near["is_ocl"])[0].all())
    assert not torch.allclose(near["coarse"], pts, atol=0.5)
    assert torch.equal(nan["coarse"], free["coarse"])
