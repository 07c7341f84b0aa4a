"""Tests of genhoi_core.geometry.bps and genhoi_core.geometry.sdf against brute-force references."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from genhoi_core.errors import GenHOIError
from genhoi_core.geometry import bps, sdf
from genhoi_core.geometry.bps import bps_distances, bps_encode, default_basis, make_basis
from genhoi_core.geometry.sdf import closest_points_on_mesh, signed_distance, winding_number

# ---------------------------------------------------------------------- references


def _closest_on_triangle_reference(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Closest point by a different method from Ericson's: the plane projection if
    it falls inside the triangle, else the best of the three clamped segments."""
    n = np.cross(b - a, c - a)
    q = p - np.dot(p - a, n) / np.dot(n, n) * n
    # Barycentric coordinates of q by areas.
    area = np.dot(np.cross(b - a, c - a), n)
    u = np.dot(np.cross(c - b, q - b), n) / area
    v = np.dot(np.cross(a - c, q - c), n) / area
    w = 1.0 - u - v
    if min(u, v, w) >= 0.0:
        return q
    best, best_d = None, np.inf
    for s, e in ((a, b), (b, c), (c, a)):
        t = np.clip(np.dot(p - s, e - s) / np.dot(e - s, e - s), 0.0, 1.0)
        x = s + t * (e - s)
        d = np.linalg.norm(p - x)
        if d < best_d:
            best, best_d = x, d
    return best


def _box_sdf(points: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Analytic SDF of the axis-aligned box [-half, half], negative inside."""
    q = np.abs(points) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


# ---------------------------------------------------------------------- BPS


def test_make_basis_uniform_in_ball_and_deterministic():
    basis = make_basis()
    assert basis.shape == (1024, 3) and basis.dtype == np.float64
    radii = np.linalg.norm(basis, axis=1)
    assert radii.max() <= 1.0
    # Uniform in volume: P(r < 0.5) = 0.5**3 = 0.125; 1024 draws, sd ~0.010.
    assert (radii < 0.5).mean() == pytest.approx(0.125, abs=0.035)
    np.testing.assert_array_equal(basis, make_basis(1024, radius=1.0, seed=0))
    assert not np.array_equal(basis, make_basis(seed=1))
    np.testing.assert_allclose(make_basis(16, radius=0.5, seed=2), 0.5 * make_basis(16, radius=1.0, seed=2))


def test_default_basis_is_cached_read_only_and_exported():
    assert default_basis() is default_basis()
    np.testing.assert_array_equal(default_basis(), make_basis())
    assert bps.DEFAULT_BASIS is default_basis()
    with pytest.raises(ValueError):
        default_basis()[0, 0] = 1.0


def test_bps_encode_matches_ckdtree():
    rng = np.random.default_rng(0)
    points = rng.normal(scale=0.2, size=(2, 300, 3))
    basis = make_basis(256, seed=5)
    deltas = bps_encode(torch.tensor(points), basis)
    dists = bps_distances(torch.tensor(points), basis)
    assert deltas.shape == (2, 256, 3) and dists.shape == (2, 256)
    for b in range(2):
        ref_d, ref_i = cKDTree(points[b]).query(basis)
        np.testing.assert_allclose(deltas[b].numpy(), points[b][ref_i] - basis, atol=1e-12)
        np.testing.assert_allclose(dists[b].numpy(), ref_d, atol=1e-12)


def test_bps_encode_default_basis_unbatched_numpy_and_center():
    rng = np.random.default_rng(1)
    points = rng.uniform(-0.1, 0.1, size=(200, 3))
    deltas = bps_encode(points)  # numpy, unbatched, default basis
    assert deltas.shape == (1024, 3) and deltas.dtype == torch.float64
    ref_d, ref_i = cKDTree(points).query(default_basis())
    np.testing.assert_allclose(deltas.numpy(), points[ref_i] - default_basis(), atol=1e-12)
    np.testing.assert_allclose(bps_distances(points).numpy(), ref_d, atol=1e-12)
    # A basis centred at c on points shifted by c gives the same code.
    center = np.array([0.5, -1.0, 2.0])
    np.testing.assert_allclose(bps_encode(points + center, center=center).numpy(), deltas.numpy(), atol=1e-12)


def test_bps_is_differentiable_and_float32():
    points = torch.tensor(np.random.default_rng(2).normal(size=(1, 50, 3)), dtype=torch.float32, requires_grad=True)
    out = bps_encode(points)
    assert out.dtype == torch.float32
    (out.sum() + bps_distances(points).sum()).backward()
    assert torch.isfinite(points.grad).all() and points.grad.abs().sum() > 0


def test_bps_rejects_bad_input():
    with pytest.raises(GenHOIError, match="shape"):
        bps_encode(np.zeros((2, 3, 4)))
    with pytest.raises(GenHOIError, match="finite"):
        bps_encode(np.full((5, 3), np.nan))
    with pytest.raises(GenHOIError, match="basis"):
        bps_encode(np.zeros((5, 3)), np.zeros((4, 2)))


# ---------------------------------------------------------------------- closest points


def test_closest_points_match_reference_on_random_triangles():
    rng = np.random.default_rng(3)
    vertices = rng.uniform(-0.5, 0.5, size=(30, 3))
    faces = rng.integers(0, 30, size=(25, 3))
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])]
    points = rng.uniform(-1.0, 1.0, size=(200, 3))
    closest, dist, face_idx = closest_points_on_mesh(points, vertices, faces)
    for i, p in enumerate(points):
        candidates = [_closest_on_triangle_reference(p, *vertices[f]) for f in faces]
        d = np.linalg.norm(np.asarray(candidates) - p, axis=1)
        assert dist[i].item() == pytest.approx(d.min(), abs=1e-12)
        np.testing.assert_allclose(closest[i].numpy(), candidates[int(face_idx[i])], atol=1e-9)
        assert d[int(face_idx[i])] == pytest.approx(d.min(), abs=1e-12)


def test_closest_points_every_voronoi_region():
    # One triangle in z=0 and a query point in each of its 7 regions, 1 m above.
    tri = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    queries = np.array([
        [-1.0, -1.0, 1.0],  # vertex A
        [2.0, -0.5, 1.0],  # vertex B
        [-0.5, 2.0, 1.0],  # vertex C
        [0.5, -1.0, 1.0],  # edge AB
        [-1.0, 0.5, 1.0],  # edge AC
        [1.0, 1.0, 1.0],  # edge BC
        [0.2, 0.2, 1.0],  # interior
    ])
    expected = np.array([
        [0, 0, 0], [1, 0, 0], [0, 1, 0], [0.5, 0, 0], [0, 0.5, 0], [0.5, 0.5, 0], [0.2, 0.2, 0],
    ], dtype=float)
    closest, dist, face_idx = closest_points_on_mesh(queries, tri, [[0, 1, 2]])
    np.testing.assert_allclose(closest.numpy(), expected, atol=1e-12)
    np.testing.assert_allclose(dist.numpy(), np.linalg.norm(queries - expected, axis=1), atol=1e-12)
    assert (face_idx == 0).all()


def test_chunking_does_not_change_results(monkeypatch):
    sphere = trimesh.creation.icosphere(subdivisions=2)
    points = np.random.default_rng(4).uniform(-1.5, 1.5, size=(300, 3))
    reference = signed_distance(points, sphere.vertices, sphere.faces)
    monkeypatch.setattr(sdf, "CPU_CHUNK_BYTES", 1)  # one point per chunk
    np.testing.assert_array_equal(signed_distance(points, sphere.vertices, sphere.faces).numpy(), reference.numpy())


def test_leading_dimensions_are_kept():
    box = trimesh.creation.box()
    points = np.zeros((2, 5, 3))
    closest, dist, face_idx = closest_points_on_mesh(points, box.vertices, box.faces)
    assert closest.shape == (2, 5, 3) and dist.shape == (2, 5) and face_idx.shape == (2, 5)
    assert signed_distance(points, box.vertices, box.faces).shape == (2, 5)
    assert winding_number(points, box.vertices, box.faces).shape == (2, 5)


# ---------------------------------------------------------------------- signed distance

UNIT_HALF = np.array([0.5, 0.5, 0.5])  # metres, half-size of the unit cube


def test_unit_cube_sdf_is_analytic():
    cube = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    rng = np.random.default_rng(5)
    points = rng.uniform(-1.0, 1.0, size=(1000, 3))
    values = signed_distance(points, cube.vertices, cube.faces).numpy()
    np.testing.assert_allclose(values, _box_sdf(points, UNIT_HALF), atol=1e-12)
    inside = np.abs(points).max(axis=1) < 0.5
    assert inside.sum() > 50 and (~inside).sum() > 50
    # Inside: minus the distance to the nearest face.
    np.testing.assert_allclose(values[inside], -(0.5 - np.abs(points[inside]).max(axis=1)), atol=1e-12)
    np.testing.assert_allclose(signed_distance([[0.0, 0.0, 0.0], [1.5, 0.0, 0.0], [1.0, 1.0, 0.0]],
                                               cube.vertices, cube.faces).numpy(),
                               [-0.5, 1.0, np.sqrt(0.5)], atol=1e-12)


def test_points_on_surface_have_zero_distance_and_finite_gradient():
    cube = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    on_surface = torch.tensor([[0.5, 0.1, 0.2], [0.5, 0.5, 0.0], [0.5, 0.5, 0.5]], requires_grad=True,
                              dtype=torch.float64)
    values = signed_distance(on_surface, cube.vertices, cube.faces)
    assert values.abs().max().item() < 1e-12
    values.sum().backward()
    assert torch.isfinite(on_surface.grad).all()


@pytest.mark.parametrize("subdivisions", [2, 3])
def test_icosphere_sdf_matches_analytic_sphere(subdivisions):
    # The icosphere's vertices lie on the unit sphere and its flat faces inside it.
    # The two surfaces are at most `gap` apart, gap = 1 - min over faces of the
    # face plane's distance to the centre (0.0178 m for 2 subdivisions, 0.0045 m for
    # 3, ~4x smaller per subdivision), and a distance function moves by at most
    # the Hausdorff distance between the surfaces, so |sdf_mesh - sdf_sphere| <= gap.
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    tri = sphere.triangles
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    gap = 1.0 - np.abs((normals * tri[:, 0]).sum(axis=1)).min()
    assert gap < {2: 0.018, 3: 0.0046}[subdivisions]
    points = np.random.default_rng(6).uniform(-1.5, 1.5, size=(1000, 3))
    values = signed_distance(points, sphere.vertices, sphere.faces).numpy()
    error = np.abs(values - (np.linalg.norm(points, axis=1) - 1.0))
    assert error.max() <= gap + 1e-12
    # Where both are clearly away from the surface the sign always agrees.
    far = np.abs(np.linalg.norm(points, axis=1) - 1.0) > gap
    assert np.array_equal(np.sign(values[far]), np.sign(np.linalg.norm(points[far], axis=1) - 1.0))


def test_sdf_gradient_is_radial_on_sphere():
    sphere = trimesh.creation.icosphere(subdivisions=3)
    points = torch.tensor([[0.0, 0.0, 2.0], [1.2, 0.9, 0.0]], dtype=torch.float64, requires_grad=True)
    signed_distance(points, sphere.vertices, sphere.faces).sum().backward()
    radial = points.detach() / points.detach().norm(dim=1, keepdim=True)
    np.testing.assert_allclose(points.grad.numpy(), radial.numpy(), atol=0.01)


def test_winding_number_closed_open_and_inverted():
    cube = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    pts = np.array([[0.0, 0.0, 0.0], [0.3, -0.2, 0.1], [2.0, 0.0, 0.0], [0.0, 0.0, -0.9]])
    np.testing.assert_allclose(winding_number(pts, cube.vertices, cube.faces).numpy(), [1, 1, 0, 0], atol=1e-12)
    inverted = cube.faces[:, ::-1].copy()
    np.testing.assert_allclose(winding_number(pts, cube.vertices, inverted).numpy(), [-1, -1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(signed_distance(pts, cube.vertices, inverted).numpy(),
                               signed_distance(pts, cube.vertices, cube.faces).numpy(), atol=1e-12)
    # Remove the two triangles of the +z face: the centre sees 5/6 of the sphere.
    normals_z = cube.face_normals[:, 2]
    open_faces = cube.faces[normals_z < 0.5]
    assert len(open_faces) == 10
    w_centre = winding_number([[0.0, 0.0, 0.0]], cube.vertices, open_faces).item()
    assert w_centre == pytest.approx(5.0 / 6.0, abs=1e-12)
    assert signed_distance([[0.0, 0.0, 0.0]], cube.vertices, open_faces).item() == pytest.approx(-0.5)


def test_float32_matches_float64():
    sphere = trimesh.creation.icosphere(subdivisions=2)
    points = np.random.default_rng(7).uniform(-1.5, 1.5, size=(200, 3))
    d64 = signed_distance(points, sphere.vertices, sphere.faces).numpy()
    d32 = signed_distance(torch.tensor(points, dtype=torch.float32), sphere.vertices, sphere.faces)
    assert d32.dtype == torch.float32
    np.testing.assert_allclose(d32.numpy(), d64, atol=1e-5)


def test_sdf_rejects_bad_input():
    cube = trimesh.creation.box()
    with pytest.raises(GenHOIError, match=r"points must have shape \(\.\.\., 3\)"):
        signed_distance(np.zeros((4, 2)), cube.vertices, cube.faces)
    with pytest.raises(GenHOIError, match=r"face indices must be in \[0, 8\)"):
        signed_distance(np.zeros((4, 3)), cube.vertices, cube.faces + 1)
    with pytest.raises(GenHOIError, match="faces must have shape"):
        signed_distance(np.zeros((4, 3)), cube.vertices, np.zeros((0, 3), dtype=int))
    with pytest.raises(GenHOIError, match="integer"):
        signed_distance(np.zeros((4, 3)), cube.vertices, cube.faces.astype(float))


# ---------------------------------------------------------------------- property tests


def _rotation(angles) -> np.ndarray:
    return trimesh.transformations.euler_matrix(*angles)[:3, :3]


_box_params = st.tuples(
    st.tuples(*[st.floats(0.05, 1.0)] * 3),  # extents, metres
    st.tuples(*[st.floats(-np.pi, np.pi)] * 3),  # Euler angles, radians
    st.tuples(*[st.floats(-0.5, 0.5)] * 3),  # centre, metres
    st.integers(0, 2**32 - 1),  # seed of the query points
)


def _posed_box_and_queries(params):
    extents, angles, centre, seed = params
    rot = _rotation(angles)
    box = trimesh.creation.box(extents=extents)
    vertices = box.vertices @ rot.T + centre
    points = np.random.default_rng(seed).uniform(-1.5, 1.5, size=(64, 3))
    local = (points - centre) @ rot  # inverse rigid transform
    analytic = _box_sdf(local, np.asarray(extents) / 2)
    keep = np.abs(analytic) > 1e-6  # the sign of points on the surface is arbitrary
    return vertices, box.faces, points[keep], local[keep], analytic[keep], np.asarray(extents) / 2


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_box_params)
def test_sdf_sign_and_value_match_analytic_posed_box(params):
    vertices, faces, points, local, analytic, half = _posed_box_and_queries(params)
    values = signed_distance(points, vertices, faces).numpy()
    contains = (np.abs(local) < half).all(axis=1)
    assert np.array_equal(values < 0, contains)
    np.testing.assert_allclose(values, analytic, atol=1e-9)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_box_params)
def test_sdf_sign_matches_trimesh_contains(params):
    pytest.importorskip("rtree", reason="trimesh's ray-based contains needs rtree")
    vertices, faces, points, _, _, _ = _posed_box_and_queries(params)
    tm = trimesh.Trimesh(vertices, faces, process=False)
    values = signed_distance(points, vertices, faces).numpy()
    assert np.array_equal(values < 0, tm.contains(points))


def test_a_grid_with_convex_pieces_reads_their_inside_as_inside():
    """An L-shaped mesh (two boxes) and one convex piece around all of it (its hull): a point in the
    notch of the L is outside the mesh, 5 cm above it, and 7 cm inside the piece (below its slanted
    face), so the grid with the piece reads it inside; a point inside the mesh keeps the deeper of the
    two, and one outside the piece keeps the mesh's distance."""
    from genhoi_core.geometry.grid_sdf import GridSDF
    from genhoi_core.geometry.mesh import ObjectMesh
    from genhoi_core.simulation.model import _hull_planes

    lower = trimesh.creation.box(extents=(0.4, 0.2, 0.1))
    lower.apply_translation((0.0, 0.0, 0.05))
    upright = trimesh.creation.box(extents=(0.1, 0.2, 0.4))
    upright.apply_translation((-0.15, 0.0, 0.2))
    union = trimesh.util.concatenate([lower, upright])
    mesh = ObjectMesh(vertices=union.vertices, faces=union.faces, name="L")
    grid = GridSDF.of_mesh(mesh)
    planes = [_hull_planes(np.asarray(union.convex_hull.vertices))]
    with_piece = grid.with_convex_pieces(planes)
    notch, inside, outside = np.array([[0.05, 0.0, 0.15]]), np.array([[0.0, 0.0, 0.05]]), np.array([[0.4, 0.0, 0.05]])
    assert grid(notch)[0] == pytest.approx(0.05, abs=0.01)
    assert with_piece(notch)[0] == pytest.approx(-0.1 / np.sqrt(2.0), abs=0.01)
    assert with_piece(inside)[0] == pytest.approx(min(grid(inside)[0], -0.05), abs=0.01)
    assert with_piece(outside)[0] == grid(outside)[0] > 0.1
    assert grid.with_convex_pieces([]) is grid
