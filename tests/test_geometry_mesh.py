"""Tests of genhoi_core.geometry.mesh.ObjectMesh: loading, validation, derived meshes, sampling."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
import torch
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from genhoi_core.errors import (
    DegenerateMeshError,
    EmptyMeshError,
    FileFormatError,
    GenHOIError,
    MeshError,
    MeshScaleError,
    MeshTooLargeError,
    NonFiniteMeshError,
)
from genhoi_core.geometry.mesh import DEFAULT_MAX_FACES, ObjectMesh

BOX_EXTENTS = (0.2, 0.3, 0.4)  # metres
BOX_VOLUME = 0.2 * 0.3 * 0.4  # cubic metres
FORMATS = ("obj", "stl", "ply", "glb", "off")
# PLY, STL and GLB as trimesh writes them store float32 coordinates.
FLOAT32_TOL = 1e-7  # metres


def _box(extents=BOX_EXTENTS) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents)


def _box_mesh(**kwargs) -> ObjectMesh:
    box = _box()
    return ObjectMesh.from_arrays(box.vertices, box.faces, **kwargs)


def _write(tmp_path, tm, ext: str, stem: str = "box"):
    path = tmp_path / f"{stem}.{ext}"
    tm.export(path)
    return path


# ---------------------------------------------------------------------- loading


@pytest.mark.parametrize("ext", FORMATS)
def test_load_box_each_format(tmp_path, ext):
    path = _write(tmp_path, _box(), ext)
    mesh = ObjectMesh.load(path)
    # STL stores a triangle soup (36 corners); load merges coincident vertices.
    assert mesh.num_vertices == 8
    assert mesh.num_faces == 12
    np.testing.assert_allclose(mesh.extent, BOX_EXTENTS, atol=FLOAT32_TOL)
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(BOX_VOLUME, rel=1e-6)
    assert mesh.name == "box"
    assert mesh.source_uri == path.resolve().as_uri()
    assert mesh.vertices.dtype == np.float64 and mesh.faces.dtype == np.int64
    # Same file, same hash, in a fresh load.
    assert ObjectMesh.load(path).sha256 == mesh.sha256


def test_sha256_matches_across_lossless_formats_and_is_golden(tmp_path):
    reference = ObjectMesh.from_trimesh(_box())
    for ext in ("obj", "off"):  # text formats that round-trip these float64 values
        assert ObjectMesh.load(_write(tmp_path, _box(), ext)).sha256 == reference.sha256
    # PLY and GLB both hold the same float32 values in the same order.
    ply = ObjectMesh.load(_write(tmp_path, _box(), "ply"))
    glb = ObjectMesh.load(_write(tmp_path, _box(), "glb"))
    assert ply.sha256 == glb.sha256 != reference.sha256
    # The hash is part of the on-disk contract (caches, logs): it follows the
    # documented byte layout, and one value is pinned.
    verts = [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]]
    faces = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]
    tetra = ObjectMesh.from_arrays(verts, faces)
    layout = (b"genhoi.ObjectMesh.v1\0" + np.array([4, 4], "<i8").tobytes()
              + np.array(verts, "<f8").tobytes() + np.array(faces, "<i8").tobytes())
    assert tetra.sha256 == hashlib.sha256(layout).hexdigest()
    assert tetra.sha256 == "c19388d1301044638997f9f4a346e843cbceddccba825262f5a8f1a89ef1da46"


def test_sha256_ignores_name_and_negative_zero():
    box = _box()
    a = ObjectMesh.from_arrays(box.vertices, box.faces, name="a", source_uri="file:///a.obj")
    b = ObjectMesh.from_arrays(box.vertices, box.faces, name="b")
    assert a.sha256 == b.sha256
    verts = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0.0], [0, 0, 0.1]])  # a tetrahedron
    negative = verts.copy()
    negative[0] = -0.0
    faces = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]
    assert ObjectMesh.from_arrays(verts, faces).sha256 == ObjectMesh.from_arrays(negative, faces).sha256
    moved = verts + [0.0, 0.0, 1e-9]
    assert ObjectMesh.from_arrays(moved, faces).sha256 != ObjectMesh.from_arrays(verts, faces).sha256


def test_load_scene_concatenates_geometries(tmp_path):
    scene = trimesh.Scene()
    scene.add_geometry(_box(), node_name="a")
    scene.add_geometry(_box(), node_name="b", transform=trimesh.transformations.translation_matrix([0.5, 0, 0]))
    path = tmp_path / "two.glb"
    scene.export(path)
    mesh = ObjectMesh.load(path)
    assert (mesh.num_vertices, mesh.num_faces) == (16, 24)
    np.testing.assert_allclose(mesh.extent, [0.7, 0.3, 0.4], atol=FLOAT32_TOL)


def test_load_scale_keyword_converts_millimetres(tmp_path):
    path = _write(tmp_path, _box(extents=(200.0, 300.0, 400.0)), "obj", stem="mm_box")
    with pytest.raises(MeshScaleError, match="millimetres"):
        ObjectMesh.load(path)
    mesh = ObjectMesh.load(path, scale=0.001, name="cup")
    np.testing.assert_allclose(mesh.extent, BOX_EXTENTS)
    assert mesh.name == "cup"


def test_from_trimesh_accepts_scene_and_rejects_point_cloud():
    scene = trimesh.Scene([_box()])
    assert ObjectMesh.from_trimesh(scene).num_faces == 12
    with pytest.raises(MeshError, match="point cloud"):
        ObjectMesh.from_trimesh(trimesh.PointCloud(np.random.default_rng(0).random((10, 3))))


def test_from_arrays_accepts_uint32_faces_like_shape_msgs():
    box = _box()
    mesh = ObjectMesh.from_arrays(box.vertices.astype(np.float32), box.faces.astype(np.uint32), name="msg")
    assert mesh.faces.dtype == np.int64 and mesh.num_faces == 12


def test_to_trimesh_round_trip_and_read_only_arrays():
    mesh = _box_mesh(name="box")
    tm = mesh.to_trimesh()
    np.testing.assert_array_equal(tm.vertices, mesh.vertices)
    np.testing.assert_array_equal(tm.faces, mesh.faces)
    tm.vertices[0] = 9.0  # a copy: the ObjectMesh is unaffected
    assert mesh.vertices[0, 0] != 9.0
    with pytest.raises(ValueError):
        mesh.vertices[0, 0] = 1.0
    with pytest.raises(ValueError):
        mesh.faces[0, 0] = 1


# ---------------------------------------------------------------------- validation

_TRI = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]])  # metres
_TET = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1]])  # metres
_TET_FACES = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]


@pytest.mark.parametrize(
    ("vertices", "faces", "error", "match"),
    [
        (np.zeros((0, 3)), np.zeros((0, 3), dtype=int), EmptyMeshError, "0 vertices"),
        (_TRI, np.zeros((0, 3), dtype=int), EmptyMeshError, "0 faces"),
        (np.where([[True, False, False], [False] * 3, [False] * 3], np.nan, _TRI), [[0, 1, 2]],
         NonFiniteMeshError, r"1 of 3 vertices .*\(1 NaN, 0 inf values\), e.g. vertex 0"),
        (np.where([[False] * 3, [True, True, False], [False, False, True]], np.inf, _TRI), [[0, 1, 2]],
         NonFiniteMeshError, r"2 of 3 vertices .*\(0 NaN, 3 inf values\)"),
        (_TRI, [[0, 1, 3]], MeshError, r"1 of 1 faces index vertices outside \[0, 3\), e.g. face 0 = \[0, 1, 3\]"),
        (_TRI, [[0, 1, -1]], MeshError, r"outside \[0, 3\)"),
        (_TRI, [[0, 1, 1], [2, 2, 2]], DegenerateMeshError, "all 2 faces have zero area"),
        ([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]], [[0, 1, 2]], DegenerateMeshError, "all 1 faces have zero area"),
        (np.full((3, 3), 0.5), [[0, 1, 2]], DegenerateMeshError,
         r"all 3 referenced vertices coincide at \[0.5, 0.5, 0.5\]"),
        (_TRI * 1e4, [[0, 1, 2]], MeshScaleError, r"extent 1000 m .*is the mesh in millimetres\? scale by 0.001"),
        (_TRI * 1e-3, [[0, 1, 2]], MeshScaleError, r"extent 0.0001 m \(0.1 mm.*is the mesh in metres\?.*scale by 1000"),
        (_TRI, [[0, 1]], MeshError, r"faces must have shape \(F, 3\)"),
        (_TRI[:, :2], [[0, 1, 2]], MeshError, r"vertices must have shape \(V, 3\)"),
        (_TRI, [[0.0, 1.0, 2.0]], MeshError, "faces must be integer"),
    ],
    ids=["no-vertices", "no-faces", "nan", "inf", "index-too-big", "index-negative", "all-repeated",
         "all-collinear", "identical-vertices", "1km", "0.1mm", "quad-shape", "2d-vertices", "float-faces"],
)
def test_validation_errors(vertices, faces, error, match):
    with pytest.raises(error, match=match):
        ObjectMesh.from_arrays(vertices, faces, name="bad")


def test_errors_are_genhoi_errors_and_value_errors():
    with pytest.raises(ValueError):
        ObjectMesh.from_arrays(np.zeros((0, 3)), np.zeros((0, 3), dtype=int))
    assert issubclass(MeshError, GenHOIError)


def test_too_many_faces_via_low_max_faces():
    box = _box()
    with pytest.raises(MeshTooLargeError, match=r"has 12 faces, over the limit of 11"):
        ObjectMesh.from_arrays(box.vertices, box.faces, max_faces=11)
    assert ObjectMesh.from_arrays(box.vertices, box.faces, max_faces=12).num_faces == 12
    assert DEFAULT_MAX_FACES == 200_000


def test_scale_range_is_overridable():
    tiny = _TET * 1e-3
    with pytest.raises(MeshScaleError):
        ObjectMesh.from_arrays(tiny, _TET_FACES)
    mesh = ObjectMesh.from_arrays(tiny, _TET_FACES, min_extent_m=1e-5)
    assert mesh.max_extent == pytest.approx(1e-4)
    huge = _TET * 100  # 10 m
    assert ObjectMesh.from_arrays(huge, _TET_FACES, max_extent_m=20.0).max_extent == pytest.approx(10.0)
    with pytest.raises(MeshScaleError, match="above the 3 m maximum"):
        ObjectMesh.from_arrays(huge, _TET_FACES)


def test_some_degenerate_faces_are_dropped_and_unreferenced_vertices_removed():
    box = _box()
    far_unused = [[50.0, 50.0, 50.0]]  # would make the extent 50 m if it were kept
    vertices = np.vstack([box.vertices, far_unused])
    faces = np.vstack([box.faces, [[0, 0, 1], [0, 1, 1]]])  # two zero-area faces
    mesh = ObjectMesh.from_arrays(vertices, faces)
    assert mesh.num_faces == 12
    assert mesh.num_dropped_faces == 2
    assert mesh.num_vertices == 8
    np.testing.assert_allclose(mesh.extent, BOX_EXTENTS)
    assert mesh.is_watertight


# ---------------------------------------------------------------------- file errors


def test_load_directory_missing_and_unknown_suffix(tmp_path):
    with pytest.raises(FileFormatError, match=f"{tmp_path}: is a directory"):
        ObjectMesh.load(tmp_path)
    with pytest.raises(FileFormatError, match="nope.obj: no such file"):
        ObjectMesh.load(tmp_path / "nope.obj")
    text = tmp_path / "mesh.txt"
    text.write_text("hello")
    with pytest.raises(FileFormatError, match="unsupported mesh format '.txt'"):
        ObjectMesh.load(text)


@pytest.mark.parametrize("ext", ["ply", "glb"])
def test_load_truncated_file(tmp_path, ext):
    full = _write(tmp_path, _box(), ext)
    data = full.read_bytes()
    truncated = tmp_path / f"truncated.{ext}"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(FileFormatError, match=rf"truncated.{ext}: cannot parse as {ext.upper()}"):
        ObjectMesh.load(truncated)


def test_load_empty_file_is_empty_mesh(tmp_path):
    empty = tmp_path / "empty.obj"
    empty.write_bytes(b"")
    with pytest.raises(EmptyMeshError, match="empty.obj: holds 0 vertices and 0 faces"):
        ObjectMesh.load(empty)


def test_load_checks_file_size_before_reading(tmp_path, monkeypatch):
    path = _write(tmp_path, _box(), "obj")
    size = path.stat().st_size

    def fail(*args, **kwargs):
        raise AssertionError("trimesh.load must not be called for an oversize file")

    monkeypatch.setattr(trimesh, "load", fail)
    with pytest.raises(MeshTooLargeError, match=rf"file is {size} bytes, over the limit of 100 bytes"):
        ObjectMesh.load(path, max_file_bytes=100)


def test_load_too_many_faces(tmp_path):
    path = _write(tmp_path, _box(), "off")
    with pytest.raises(MeshTooLargeError, match="12 faces, over the limit of 6"):
        ObjectMesh.load(path, max_faces=6)


# ---------------------------------------------------------------------- derived meshes


def test_canonicalised_offset_box_has_zero_centroid():
    offset = np.array([1.0, -2.0, 0.5])
    mesh = ObjectMesh.from_trimesh(_box().apply_translation(offset))
    canonical, removed = mesh.canonicalised()
    np.testing.assert_allclose(removed, offset, atol=1e-12)
    np.testing.assert_allclose(canonical.centroid(), 0.0, atol=1e-12)
    np.testing.assert_allclose(canonical.vertices + removed, mesh.vertices, atol=1e-12)
    assert canonical.sha256 != mesh.sha256 and canonical.num_faces == 12


def test_centroid_is_volume_centroid_when_watertight_else_area_centroid():
    # A tetrahedron's volume centroid is its vertex mean; its surface centroid is not.
    verts = np.array([[0, 0, 0], [0.3, 0, 0], [0, 0.3, 0], [0, 0, 0.3]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    tetra = ObjectMesh.from_arrays(verts, faces)
    assert tetra.is_watertight
    np.testing.assert_allclose(tetra.centroid(), verts.mean(axis=0), atol=1e-12)
    assert tetra.volume == pytest.approx(0.3**3 / 6)
    # Remove one face: open mesh, so the area-weighted centroid of the 3 faces left.
    open_tetra = ObjectMesh.from_arrays(verts, faces[:3])
    assert not open_tetra.is_watertight
    tm = trimesh.Trimesh(verts, faces[:3], process=False)
    expected = (tm.area_faces[:, None] * tm.triangles_center).sum(0) / tm.area
    np.testing.assert_allclose(open_tetra.centroid(), expected, atol=1e-12)
    # Volume of an open mesh is that of the convex hull.
    assert open_tetra.volume == pytest.approx(0.3**3 / 6)


def test_flat_mesh_is_refused():
    with pytest.raises(DegenerateMeshError, match="the mesh is flat"):
        ObjectMesh.from_arrays(_TRI, [[0, 1, 2]])


def test_flipped_face_is_not_watertight():
    box = _box()
    faces = box.faces.copy()
    faces[0] = faces[0, ::-1]
    assert not ObjectMesh.from_arrays(box.vertices, faces).is_watertight


def test_scaled_and_scaled_to_extent():
    mesh = _box_mesh()
    np.testing.assert_allclose(mesh.scaled(2.0).extent, [0.4, 0.6, 0.8])
    np.testing.assert_allclose(mesh.scaled_to_extent(0.1).extent, [0.05, 0.075, 0.1])
    with pytest.raises(MeshScaleError, match="finite and positive"):
        mesh.scaled(-1.0)
    with pytest.raises(MeshScaleError, match="above the 3 m maximum"):
        mesh.scaled(100.0)
    # Limits travel with the mesh.
    relaxed = _box_mesh(max_extent_m=100.0)
    assert relaxed.scaled(100.0).max_extent == pytest.approx(40.0)


def test_transformed_rotates_then_translates():
    mesh = _box_mesh()
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # +90 deg about z
    moved = mesh.transformed(rot, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(moved.vertices, mesh.vertices @ rot.T + [1.0, 2.0, 3.0])
    np.testing.assert_allclose(moved.extent, [0.3, 0.2, 0.4], atol=1e-12)
    with pytest.raises(GenHOIError, match="proper rotation"):
        mesh.transformed(np.diag([1.0, 1.0, -1.0]), np.zeros(3))
    with pytest.raises(GenHOIError, match=r"rotation \(3, 3\)"):
        mesh.transformed(np.eye(4), np.zeros(3))


# ---------------------------------------------------------------------- sampling


def test_sample_surface_is_deterministic_and_on_the_surface():
    mesh = _box_mesh()
    a = mesh.sample_surface(500, seed=7)
    assert a.shape == (500, 3) and a.dtype == np.float64
    np.testing.assert_array_equal(a, mesh.sample_surface(500, seed=7))
    assert not np.array_equal(a, mesh.sample_surface(500, seed=8))
    assert np.abs(mesh.signed_distance(a)).max() < 1e-6
    # Independent of numpy's global RNG state.
    np.random.seed(123)
    np.testing.assert_array_equal(a, mesh.sample_surface(500, seed=7))


def test_sample_surface_is_area_weighted():
    mesh = _box_mesh()
    points = mesh.sample_surface(20_000, seed=0)
    half = np.asarray(BOX_EXTENTS) / 2
    # Faces normal to z (0.2 x 0.3 m each) hold 0.06 / 0.52 of the area.
    on_z_faces = np.isclose(np.abs(points[:, 2]), half[2]).mean()
    assert on_z_faces == pytest.approx(2 * 0.06 / 0.52, abs=0.01)


def test_farthest_points_spread_and_deterministic():
    mesh = _box_mesh()
    fps = mesh.farthest_points(64, seed=3)
    assert fps.shape == (64, 3)
    np.testing.assert_array_equal(fps, mesh.farthest_points(64, seed=3))
    assert np.abs(mesh.signed_distance(fps)).max() < 1e-6
    random_subset = mesh.sample_surface(64, seed=3)

    def min_gap(p):
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)
        return d[~np.eye(len(p), dtype=bool)].min()

    assert min_gap(fps) > 2 * min_gap(random_subset)


def test_signed_distance_numpy_and_torch():
    mesh = _box_mesh()
    points = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.5]])
    expected = np.array([-0.1, 0.3])  # centre: 0.1 m to the x faces; 0.3 m above the top
    out = mesh.signed_distance(points)
    assert isinstance(out, np.ndarray)
    np.testing.assert_allclose(out, expected, atol=1e-12)
    out_t = mesh.signed_distance(torch.tensor(points, dtype=torch.float32))
    assert isinstance(out_t, torch.Tensor) and out_t.dtype == torch.float32
    np.testing.assert_allclose(out_t.numpy(), expected, atol=1e-6)


# ---------------------------------------------------------------------- fuzzing

_small_floats = st.one_of(
    st.floats(min_value=-1.0, max_value=1.0),  # metres
    st.sampled_from([np.nan, np.inf, -np.inf, 1e4, 1e-9]),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    vertices=hnp.arrays(np.float64, st.tuples(st.integers(0, 6), st.just(3)), elements=_small_floats),
    faces=hnp.arrays(np.int64, st.tuples(st.integers(0, 6), st.just(3)), elements=st.integers(-1, 6)),
)
def test_from_arrays_either_validates_or_raises_mesh_error(vertices, faces):
    try:
        mesh = ObjectMesh.from_arrays(vertices, faces)
    except MeshError:
        return
    assert np.isfinite(mesh.vertices).all()
    assert mesh.faces.min() >= 0 and mesh.faces.max() < mesh.num_vertices
    assert (mesh.face_areas > 0).all()
    assert 0.01 <= mesh.max_extent <= 3.0
