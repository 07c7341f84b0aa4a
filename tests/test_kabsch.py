import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from genhoi_core.errors import GenHOIError
from genhoi_core.nn.kabsch import apply_rigid, kabsch


def _random_rigid(batch, seed, dtype=torch.float32):
    rot = torch.tensor(Rotation.random(batch, random_state=seed).as_matrix(), dtype=dtype)
    gen = torch.Generator().manual_seed(seed)
    trans = torch.randn(batch, 3, generator=gen, dtype=dtype)
    return rot, trans


def _points(batch, n, seed, dtype=torch.float32):
    gen = torch.Generator().manual_seed(seed + 100)
    return torch.randn(batch, n, 3, generator=gen, dtype=dtype) * 0.2  # object-sized, metres


def test_recovers_known_rotations_and_translations_float32():
    rot, trans = _random_rigid(16, seed=0)
    source = _points(16, 100, seed=0)
    target = apply_rigid(source, rot, trans)
    r, t = kabsch(source, target)
    assert r.dtype == torch.float32 and t.dtype == torch.float32
    assert r.shape == (16, 3, 3) and t.shape == (16, 3)
    assert float((r - rot).abs().max()) < 1e-4
    assert float((t - trans).abs().max()) < 1e-4
    assert float((apply_rigid(source, r, t) - target).abs().max()) < 1e-4


def test_recovers_in_float64_to_machine_precision():
    rot, trans = _random_rigid(8, seed=1, dtype=torch.float64)
    source = _points(8, 30, seed=1, dtype=torch.float64)
    r, t = kabsch(source, apply_rigid(source, rot, trans))
    assert float((r - rot).abs().max()) < 1e-12
    assert float((t - trans).abs().max()) < 1e-12


def test_matches_scipy_align_vectors_on_noisy_weighted_data():
    rot, trans = _random_rigid(4, seed=2, dtype=torch.float64)
    source = _points(4, 40, seed=2, dtype=torch.float64)
    gen = torch.Generator().manual_seed(3)
    target = apply_rigid(source, rot, trans) + 0.02 * torch.randn(4, 40, 3, generator=gen, dtype=torch.float64)
    weights = torch.rand(4, 40, generator=gen, dtype=torch.float64)
    r, _ = kabsch(source, target, weights)
    for b in range(4):
        w = weights[b].numpy() / weights[b].sum().item()
        sc = source[b].numpy() - (w[:, None] * source[b].numpy()).sum(0)
        tc = target[b].numpy() - (w[:, None] * target[b].numpy()).sum(0)
        ref, _ = Rotation.align_vectors(tc, sc, weights=w)
        np.testing.assert_allclose(r[b].numpy(), ref.as_matrix(), atol=1e-9)


def test_reflection_returns_proper_rotation():
    source = _points(3, 50, seed=4, dtype=torch.float64)
    mirror = torch.diag(torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64))
    target = source @ mirror.T + torch.tensor([0.1, 0.2, 0.3], dtype=torch.float64)
    r, t = kabsch(source, target)
    eye = torch.eye(3, dtype=torch.float64).expand(3, 3, 3)
    assert torch.allclose(torch.linalg.det(r), torch.ones(3, dtype=torch.float64), atol=1e-12)
    assert torch.allclose(r @ r.transpose(1, 2), eye, atol=1e-12)
    # It is the best proper rotation: the same as scipy's (det-corrected) Kabsch.
    for b in range(3):
        sc = source[b].numpy() - source[b].numpy().mean(0)
        tc = target[b].numpy() - target[b].numpy().mean(0)
        ref, _ = Rotation.align_vectors(tc, sc)
        np.testing.assert_allclose(r[b].numpy(), ref.as_matrix(), atol=1e-9)


def test_zero_weight_outliers_are_ignored():
    rot, trans = _random_rigid(2, seed=5)
    source = _points(2, 50, seed=5)
    target = apply_rigid(source, rot, trans)
    target[:, :10] += 5.0 * torch.randn(2, 10, 3, generator=torch.Generator().manual_seed(6))  # outliers
    weights = torch.ones(2, 50)
    weights[:, :10] = 0.0
    r, t = kabsch(source, target, weights)
    assert float((r - rot).abs().max()) < 1e-4
    assert float((t - trans).abs().max()) < 1e-4
    r_unweighted, _ = kabsch(source, target)
    assert float((r_unweighted - rot).abs().max()) > 1e-2  # the outliers matter without the weights


def test_gradients_flow_and_match_finite_differences():
    gen = torch.Generator().manual_seed(7)
    source = torch.randn(2, 8, 3, generator=gen, dtype=torch.float64, requires_grad=True)
    target = torch.randn(2, 8, 3, generator=gen, dtype=torch.float64, requires_grad=True)
    weights = (torch.rand(2, 8, generator=gen, dtype=torch.float64) + 0.1).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda s, y, w: kabsch(s, y, w), (source, target, weights))
    r, t = kabsch(source.float(), target.float(), weights.float())
    (r.sum() + t.sum()).backward()
    for name, x in (("source", source), ("target", target), ("weights", weights)):
        assert x.grad is not None and torch.isfinite(x.grad).all(), name
        assert float(x.grad.abs().sum()) > 0, name


def test_gradients_are_finite_for_symmetric_objects():
    # Cube corners fitted to themselves: the cross covariance is a multiple of the
    # identity (three equal singular values); plain SVD autograd gives inf/NaN here.
    corners = torch.tensor(
        [[x, y, z] for x in (-1.0, 1.0) for y in (-1.0, 1.0) for z in (-1.0, 1.0)], dtype=torch.float64
    )[None] * 0.1
    source = corners.clone().requires_grad_(True)
    target = corners.clone().requires_grad_(True)
    r, t = kabsch(source, target)
    assert torch.allclose(r, torch.eye(3, dtype=torch.float64)[None], atol=1e-12)
    (r * torch.randn(1, 3, 3, generator=torch.Generator().manual_seed(8), dtype=torch.float64)).sum().backward()
    assert torch.isfinite(source.grad).all() and torch.isfinite(target.grad).all()
    # A cylinder-like object (two equal singular values), slightly rotated.
    angles = torch.linspace(0, 2 * torch.pi, 13, dtype=torch.float64)[:-1]
    ring = torch.stack([torch.cos(angles), torch.sin(angles), torch.zeros(12, dtype=torch.float64)], -1)
    cyl = torch.cat([ring + torch.tensor([0, 0, 0.5], dtype=torch.float64), ring - torch.tensor([0, 0, 0.5],
                    dtype=torch.float64)])[None].requires_grad_(True)
    rot, trans = _random_rigid(1, seed=9, dtype=torch.float64)
    r, t = kabsch(cyl, apply_rigid(cyl, rot, trans))
    assert float((r.detach() - rot).abs().max()) < 1e-10
    (r.sum() + t.sum()).backward()
    assert torch.isfinite(cyl.grad).all()


def test_degenerate_inputs_fall_back_gracefully():
    # All source points coincide: rotation undetermined -> identity, t = mean(target) - mean(source).
    source = torch.full((1, 5, 3), 0.3, requires_grad=True)
    target = torch.randn(1, 5, 3, generator=torch.Generator().manual_seed(10))
    r, t = kabsch(source, target)
    assert torch.allclose(r, torch.eye(3)[None])
    assert torch.allclose(t, target.mean(1) - 0.3, atol=1e-6)
    (r.sum() + t.sum()).backward()
    assert torch.isfinite(source.grad).all()
    # Collinear points: a proper rotation that maps the line onto the target line.
    line = torch.linspace(-1, 1, 7)[:, None] * torch.tensor([[1.0, 2.0, 0.5]])
    rot, trans = _random_rigid(1, seed=11)
    source = line[None].clone().requires_grad_(True)
    r, t = kabsch(source, apply_rigid(line[None], rot, trans))
    assert abs(float(torch.linalg.det(r.detach())) - 1.0) < 1e-5
    assert float((apply_rigid(line[None], r.detach(), t.detach()) - apply_rigid(line[None], rot, trans)).abs().max()) < 1e-4
    (r.sum() + t.sum()).backward()
    assert torch.isfinite(source.grad).all()


def test_apply_rigid_broadcasts_one_transform():
    rot, trans = _random_rigid(1, seed=12)
    points = _points(4, 6, seed=12)
    out = apply_rigid(points, rot[0], trans[0])
    assert out.shape == (4, 6, 3)
    assert torch.allclose(out[2], points[2] @ rot[0].T + trans[0])
    with pytest.raises(GenHOIError, match=r"\[\.\.\., 3, 3\]"):
        apply_rigid(points, torch.eye(4), trans[0])


def test_validation_errors():
    source = torch.rand(2, 5, 3)
    with pytest.raises(GenHOIError, match="same shape"):
        kabsch(source, torch.rand(2, 6, 3))
    with pytest.raises(GenHOIError, match=r"\[B, N, 3\]"):
        kabsch(source[..., :2], source[..., :2])
    with pytest.raises(GenHOIError, match=r"\[B=2, N=5\]"):
        kabsch(source, source, torch.ones(2, 4))
    with pytest.raises(GenHOIError, match="non-negative"):
        kabsch(source, source, -torch.ones(2, 5))
    with pytest.raises(GenHOIError, match="positive sum"):
        kabsch(source, source, torch.zeros(2, 5))
