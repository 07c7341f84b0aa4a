
import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from genhoi_core.errors import GenHOIError
from genhoi_core.geometry.pointops import ball_query, farthest_point_sample, index_points, knn, square_distance


def _cloud(*shape, seed=0, dtype=torch.float64):
    gen = torch.Generator().manual_seed(seed)
    return torch.rand(*shape, generator=gen, dtype=dtype)


def _fps_reference(points: np.ndarray, num_samples: int, start: int) -> list[int]:
    """Per-sample Python FPS on one cloud [N, 3]."""
    n = points.shape[0]
    min_d2 = np.full(n, np.inf)
    chosen = [start]
    for _ in range(num_samples - 1):
        d2 = ((points - points[chosen[-1]]) ** 2).sum(-1)
        min_d2 = np.minimum(min_d2, d2)
        candidates = min_d2.copy()
        candidates[chosen] = -1.0
        chosen.append(int(np.argmax(candidates)))
    return chosen


def _ball_query_reference(points: np.ndarray, centroids: np.ndarray, radius: float, num_samples: int) -> np.ndarray:
    out = np.zeros((centroids.shape[0], num_samples), dtype=np.int64)
    for s, c in enumerate(centroids):
        d2 = ((points - c) ** 2).sum(-1)
        found = [i for i in range(points.shape[0]) if d2[i] < radius**2][:num_samples]
        if not found:
            found = [int(np.argmin(d2))]
        out[s] = found + [found[0]] * (num_samples - len(found))
    return out


# ---------------------------------------------------------------- farthest point sampling


def test_fps_matches_bruteforce_reference_with_start_index():
    points = _cloud(3, 64, 3, seed=1)
    start = torch.tensor([0, 17, 63])
    idx = farthest_point_sample(points, 16, start_index=start)
    assert idx.shape == (3, 16)
    assert idx.dtype == torch.long
    for b in range(3):
        assert idx[b].tolist() == _fps_reference(points[b].numpy(), 16, int(start[b]))


def test_fps_matches_reference_in_float32():
    points = _cloud(2, 200, 3, seed=2, dtype=torch.float32)
    idx = farthest_point_sample(points, 50)
    for b in range(2):
        assert idx[b].tolist() == _fps_reference(points[b].numpy().astype(np.float64), 50, 0)


def test_fps_default_start_is_zero_indices_distinct_and_deterministic():
    points = _cloud(4, 300, 3, seed=3)
    idx = farthest_point_sample(points, 300)  # all points: a permutation
    assert idx[:, 0].tolist() == [0, 0, 0, 0]
    for b in range(4):
        assert sorted(idx[b].tolist()) == list(range(300))
    assert torch.equal(idx, farthest_point_sample(points, 300))


def test_fps_on_a_line_concrete_order():
    x = torch.tensor([0.0, 1.0, 2.0, 3.0, 10.0])
    points = torch.stack([x, torch.zeros(5), torch.zeros(5)], dim=-1)[None]
    # 0 -> farthest 10 (idx 4) -> 3 (idx 3, dist 3) -> tie 1 and 2 at dist 1: lowest index 1 -> 2
    assert farthest_point_sample(points, 5).tolist() == [[0, 4, 3, 1, 2]]
    assert farthest_point_sample(points, 2, start_index=torch.tensor([4])).tolist() == [[4, 0]]


def test_fps_with_duplicate_points_stays_distinct_and_covers_locations():
    base = _cloud(10, 3, seed=4)
    points = base.repeat(4, 1)[None]  # 40 points, 10 distinct locations, 4 copies each
    idx = farthest_point_sample(points, 20)[0]
    assert len(set(idx.tolist())) == 20
    # The first 10 samples hit the 10 distinct locations once each.
    assert sorted(i % 10 for i in idx[:10].tolist()) == list(range(10))


def test_fps_loops_over_samples_not_points(monkeypatch):
    # FPS may loop once per sample; a per-point or per-batch Python loop would show
    # up as far more argmax calls than samples.
    calls = []
    real_argmax = torch.Tensor.argmax
    monkeypatch.setattr(torch.Tensor, "argmax", lambda self, *a, **k: calls.append(1) or real_argmax(self, *a, **k))
    idx = farthest_point_sample(torch.rand(32, 4096, 3), 64)
    assert idx.shape == (32, 64)
    assert len(calls) <= 64


def test_fps_errors_name_the_shapes():
    with pytest.raises(GenHOIError, match=r"\[B, N, 3\]"):
        farthest_point_sample(torch.rand(10, 3), 4)
    with pytest.raises(GenHOIError, match=r"N=10"):
        farthest_point_sample(torch.rand(1, 10, 3), 11)
    with pytest.raises(GenHOIError, match=r"\[B=2\]"):
        farthest_point_sample(torch.rand(2, 10, 3), 4, start_index=torch.tensor([0]))
    with pytest.raises(GenHOIError, match=r"\[0, N=10\)"):
        farthest_point_sample(torch.rand(1, 10, 3), 4, start_index=torch.tensor([10]))
    with pytest.raises(GenHOIError, match="finite"):
        farthest_point_sample(torch.full((1, 10, 3), float("nan")), 4)
    with pytest.raises(ValueError):  # GenHOIError is a ValueError
        farthest_point_sample(torch.rand(1, 10, 3), 0)


# ---------------------------------------------------------------- index_points


def test_index_points_matches_advanced_indexing_and_is_differentiable():
    points = _cloud(2, 20, 5, seed=5).requires_grad_(True)
    gen = torch.Generator().manual_seed(6)
    idx = torch.randint(0, 20, (2, 4, 3), generator=gen)
    out = index_points(points, idx)
    assert out.shape == (2, 4, 3, 5)
    for b in range(2):
        assert torch.equal(out[b], points[b][idx[b]])
    out.sum().backward()
    counts = torch.stack([torch.bincount(idx[b].flatten(), minlength=20) for b in range(2)]).double()
    assert torch.equal(points.grad, counts[..., None].expand(2, 20, 5))


def test_index_points_flat_indices_and_errors():
    points = _cloud(1, 5, 3, seed=7)
    assert torch.equal(index_points(points, torch.tensor([[4, 0]])), points[:, [4, 0]])
    with pytest.raises(GenHOIError, match="same batch size"):
        index_points(points, torch.zeros(2, 3, dtype=torch.long))
    with pytest.raises(GenHOIError, match="integer"):
        index_points(points, torch.zeros(1, 3))


# ---------------------------------------------------------------- knn


def test_knn_matches_kdtree_and_is_sorted():
    query = _cloud(2, 30, 3, seed=8)
    points = _cloud(2, 100, 3, seed=9)
    dist2, idx = knn(query, points, 7)
    assert dist2.shape == (2, 30, 7) and idx.shape == (2, 30, 7)
    for b in range(2):
        ref_d, ref_i = cKDTree(points[b].numpy()).query(query[b].numpy(), k=7)
        np.testing.assert_array_equal(idx[b].numpy(), ref_i)
        np.testing.assert_allclose(dist2[b].numpy(), ref_d**2, rtol=0, atol=1e-12)
    assert bool((dist2[..., 1:] >= dist2[..., :-1]).all())


def test_knn_self_query_finds_itself_first_and_gradients_flow():
    points = _cloud(1, 50, 3, seed=10, dtype=torch.float32).requires_grad_(True)
    dist2, idx = knn(points, points, 3)
    assert idx[0, :, 0].tolist() == list(range(50))
    assert dist2[0, :, 0].abs().max().item() == 0.0
    dist2.sum().backward()
    assert points.grad is not None and torch.isfinite(points.grad).all()
    assert points.grad.abs().sum().item() > 0


def test_knn_chunked_path_matches(monkeypatch):
    import genhoi_core.geometry.pointops as pointops

    query = _cloud(2, 40, 3, seed=11)
    points = _cloud(2, 60, 3, seed=12)
    full = knn(query, points, 5)
    monkeypatch.setattr(pointops, "_MAX_BLOCK_ELEMENTS", 2 * 60 * 7)  # chunks of 7 queries
    chunked = knn(query, points, 5)
    assert torch.equal(full[1], chunked[1]) and torch.equal(full[0], chunked[0])


def test_knn_errors():
    with pytest.raises(GenHOIError, match=r"N=4"):
        knn(torch.rand(1, 2, 3), torch.rand(1, 4, 3), 5)
    with pytest.raises(GenHOIError, match=r"query must have shape \[B, N, 3\]"):
        knn(torch.rand(1, 2, 2), torch.rand(1, 4, 3), 1)
    with pytest.raises(GenHOIError, match="same batch size"):
        knn(torch.rand(2, 2, 3), torch.rand(1, 4, 3), 1)


def test_square_distance_matches_cdist():
    a, b = _cloud(2, 9, 3, seed=13), _cloud(2, 11, 3, seed=14)
    assert torch.allclose(square_distance(a, b), torch.cdist(a, b) ** 2, atol=1e-12)


# ---------------------------------------------------------------- ball_query


def test_ball_query_matches_bruteforce_reference():
    points = _cloud(2, 120, 3, seed=15)
    centroids = _cloud(2, 25, 3, seed=16)
    for radius, num_samples in ((0.1, 4), (0.2, 8), (0.35, 16)):
        idx = ball_query(points, centroids, radius=radius, num_samples=num_samples)
        assert idx.shape == (2, 25, num_samples)
        for b in range(2):
            ref = _ball_query_reference(points[b].numpy(), centroids[b].numpy(), radius, num_samples)
            np.testing.assert_array_equal(idx[b].numpy(), ref)


def test_ball_query_centroids_from_fps_find_themselves():
    points = _cloud(3, 500, 3, seed=17, dtype=torch.float32)
    fps = farthest_point_sample(points, 64)
    centroids = index_points(points, fps)
    idx = ball_query(points, centroids, radius=0.01, num_samples=8)
    # Points are sparse at this radius: every slot holds the centroid itself or a true neighbour.
    assert bool((idx == fps[..., None]).any(-1).all())
    d2 = ((index_points(points, idx) - centroids[:, :, None]) ** 2).sum(-1)
    assert float(d2.max()) < 0.01**2


def test_ball_query_padding_and_fallback_concrete():
    x = torch.tensor([0.0, 0.05, 1.0, 0.08, 3.0])
    points = torch.stack([x, torch.zeros(5), torch.zeros(5)], dim=-1)[None]
    centroids = torch.tensor([[[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [1.0, 0.0, 0.0]]])
    idx = ball_query(points, centroids, radius=0.1, num_samples=4)
    assert idx.tolist() == [[[0, 1, 3, 0], [2, 2, 2, 2], [2, 2, 2, 2]]]  # padded; none found -> nearest (idx 2)
    wide = ball_query(points, centroids[:, :1], radius=10.0, num_samples=7)  # num_samples > N
    assert wide.tolist() == [[[0, 1, 2, 3, 4, 0, 0]]]


def test_ball_query_chunked_path_matches(monkeypatch):
    import genhoi_core.geometry.pointops as pointops

    points = _cloud(2, 80, 3, seed=18)
    centroids = _cloud(2, 30, 3, seed=19)
    full = ball_query(points, centroids, radius=0.3, num_samples=6)
    monkeypatch.setattr(pointops, "_MAX_BLOCK_ELEMENTS", 2 * 80 * 4)
    assert torch.equal(full, ball_query(points, centroids, radius=0.3, num_samples=6))


def test_ball_query_errors():
    pts = torch.rand(1, 10, 3)
    with pytest.raises(GenHOIError, match="radius"):
        ball_query(pts, pts, radius=0.0, num_samples=4)
    with pytest.raises(GenHOIError, match="num_samples"):
        ball_query(pts, pts, radius=0.1, num_samples=0)
    with pytest.raises(GenHOIError, match=r"centroids must have shape \[B, N, 3\]"):
        ball_query(pts, torch.rand(1, 4), radius=0.1, num_samples=4)
