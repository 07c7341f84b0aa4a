"""`ObjectMesh`: the one object-geometry type of genhoi.

An :class:`ObjectMesh` is an immutable, validated triangle mesh in metres. Every
way of making one (:meth:`ObjectMesh.load`, :meth:`ObjectMesh.from_arrays`,
:meth:`ObjectMesh.from_trimesh`, the constructor itself, and the derived meshes of
:meth:`~ObjectMesh.scaled`, :meth:`~ObjectMesh.transformed`,
:meth:`~ObjectMesh.canonicalised`) runs the same validation, so code that holds an
``ObjectMesh`` never re-checks it. Each defect raises its own
:class:`genhoi_core.errors.MeshError` subclass with a message that says what is
wrong and, for scale, how to fix it:

==========================================  =====================================
defect                                      exception
==========================================  =====================================
no vertices or no faces                     :class:`EmptyMeshError`
NaN / inf vertex coordinates                :class:`NonFiniteMeshError`
more faces than ``max_faces``               :class:`MeshTooLargeError`
more vertices than 3 x ``max_faces``        :class:`MeshTooLargeError`
file bigger than ``max_file_bytes``         :class:`MeshTooLargeError`
face index < 0 or >= number of vertices     :class:`MeshError` (no finer class)
all vertices identical / all faces zero-    :class:`DegenerateMeshError`
area
largest extent outside [1 cm, 3 m]          :class:`MeshScaleError`
missing / directory / unparsable file       :class:`FileFormatError`
==========================================  =====================================

Repairs done silently (documented, deterministic):

* faces of zero area (repeated indices, collinear corners) are dropped when at
  least one face is fine; :meth:`ObjectMesh.num_dropped_faces` says how many;
* vertices no face references are dropped (they would distort the extent and
  the centroid); the remaining vertices keep their order;
* :meth:`ObjectMesh.load` merges exactly coincident vertices (STL and some OBJ
  exporters store a triangle soup), again keeping first-occurrence order.
"""

from __future__ import annotations

import hashlib
import io
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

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

__all__ = [
    "DEFAULT_MAX_EXTENT_M",
    "DEFAULT_MAX_FACES",
    "DEFAULT_MAX_FILE_BYTES",
    "DEFAULT_MAX_VERTICES",
    "DEFAULT_MIN_EXTENT_M",
    "SUPPORTED_SUFFIXES",
    "ObjectMesh",
]

DEFAULT_MAX_FACES = 200_000  # faces; bounds the cost of brute-force SDF queries and sampling
DEFAULT_MAX_FILE_BYTES = 128 * 2**20  # bytes, files above this are refused before parsing
_TEXT_FORMATS = ("obj", "off")  # always text (STL and PLY may be binary, GLB is)
_VERTICES_PER_FACE = 3  # a mesh of F triangles references at most 3F vertices; more are refused, not held
DEFAULT_MAX_VERTICES = _VERTICES_PER_FACE * DEFAULT_MAX_FACES  # vertices, the limit at the default max_faces
DEFAULT_MIN_EXTENT_M = 0.01  # metres, largest side of the smallest plausible object (1 cm)
DEFAULT_MAX_EXTENT_M = 3.0  # metres, largest side of the largest object a person moves (3 m)
SUPPORTED_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".off")  # formats read through trimesh

# A face counts as zero-area below this fraction of (largest extent)^2. The float64
# rounding error of a cross product is ~2e-16 * edge^2, so 1e-14 is safely above
# noise yet far below any face that carries geometry.
_FLAT_THICKNESS_FRACTION = 1e-6  # thinnest extent / largest extent below which a mesh is a flat sheet
_DEGENERATE_AREA_FRACTION = 1e-14
# Largest |R^T R - I| entry (and |det R - 1|) accepted by `transformed`; unitless.
_ROTATION_TOLERANCE = 1e-6
# Units whose conversion to metres may explain an implausibly large extent.
_LARGE_UNIT_HINTS = (("millimetres", 1e-3), ("centimetres", 1e-2), ("inches", 0.0254))
# Prefix of the hashed bytes, so a change of the canonical layout changes every hash.
_HASH_DOMAIN = b"genhoi.ObjectMesh.v1\0"
# Number of vertices/faces shown in an error message before eliding.
_MAX_EXAMPLES = 3


class ObjectMesh:
    """An immutable, validated triangle mesh in metres.

    Arrays are read-only: ``vertices`` is float64 ``(V, 3)`` in metres and ``faces``
    is int64 ``(F, 3)`` of vertex indices, counter-clockwise seen from outside
    where the source mesh is oriented that way. ``name`` is a human label;
    ``source_uri`` says where the geometry came from (a ``file://`` URI for
    :meth:`load`), neither enters :attr:`sha256`.

    The extent limits (``min_extent_m``, ``max_extent_m``) and ``max_faces`` a mesh
    was built with travel with it: :meth:`scaled`, :meth:`transformed` and
    :meth:`canonicalised` validate their result against the same limits.
    """

    __slots__ = (
        "_vertices",
        "_faces",
        "_name",
        "_source_uri",
        "_num_dropped_faces",
        "_max_faces",
        "_min_extent_m",
        "_max_extent_m",
        "_cache",
    )

    def __init__(
        self,
        *,
        vertices: Any,
        faces: Any,
        name: str = "",
        source_uri: str = "",
        max_faces: int = DEFAULT_MAX_FACES,
        min_extent_m: float = DEFAULT_MIN_EXTENT_M,
        max_extent_m: float = DEFAULT_MAX_EXTENT_M,
    ):
        _check_limits(max_faces, min_extent_m, max_extent_m)
        label = _label(name, source_uri)
        vertices, faces, dropped = _validated_arrays(
            vertices, faces, label=label, max_faces=max_faces,
            min_extent_m=min_extent_m, max_extent_m=max_extent_m,
        )
        vertices.flags.writeable = False
        faces.flags.writeable = False
        self._vertices = vertices
        self._faces = faces
        self._name = str(name)
        self._source_uri = str(source_uri)
        self._num_dropped_faces = dropped
        self._max_faces = int(max_faces)
        self._min_extent_m = float(min_extent_m)
        self._max_extent_m = float(max_extent_m)
        # Lazily computed derived values; safe because the arrays are read-only.
        self._cache: dict[str, Any] = {}

    # ------------------------------------------------------------------ constructors

    @classmethod
    def from_arrays(
        cls,
        vertices: Any,
        faces: Any,
        *,
        name: str = "",
        source_uri: str = "",
        scale: float = 1.0,
        max_faces: int = DEFAULT_MAX_FACES,
        min_extent_m: float = DEFAULT_MIN_EXTENT_M,
        max_extent_m: float = DEFAULT_MAX_EXTENT_M,
    ) -> "ObjectMesh":
        """Builds a mesh from ``vertices (V, 3)`` and integer ``faces (F, 3)``.

        Suits e.g. a ``shape_msgs/Mesh`` (vertices as points, ``vertex_indices`` as
        faces). ``scale`` multiplies the vertices before validation, so a mesh in
        millimetres is accepted with ``scale=0.001``.
        """
        label = _label(name, source_uri)
        if faces is None:
            raise EmptyMeshError(f"{label}: has vertices but no faces; a mesh needs at least one triangle")
        _check_limits(max_faces, min_extent_m, max_extent_m)
        _check_sizes(label, _length(vertices), _length(faces), max_faces)
        vertices = _as_vertex_array(vertices, label=label)
        return cls(
            vertices=vertices * _check_scale_factor(scale), faces=faces, name=name,
            source_uri=source_uri, max_faces=max_faces, min_extent_m=min_extent_m,
            max_extent_m=max_extent_m,
        )

    @classmethod
    def from_trimesh(
        cls,
        tm: Any,
        *,
        name: str | None = None,
        source_uri: str = "",
        scale: float = 1.0,
        max_faces: int = DEFAULT_MAX_FACES,
        min_extent_m: float = DEFAULT_MIN_EXTENT_M,
        max_extent_m: float = DEFAULT_MAX_EXTENT_M,
    ) -> "ObjectMesh":
        """Builds a mesh from a ``trimesh.Trimesh`` (or a ``trimesh.Scene``, whose
        geometries are concatenated with their scene-graph transforms applied)."""
        import trimesh  # deferred: only the trimesh-facing constructors need it

        if isinstance(tm, trimesh.Scene):
            tm = tm.to_mesh() if tm.geometry else trimesh.Trimesh()
        if not isinstance(tm, trimesh.Trimesh):
            raise MeshError(
                f"from_trimesh needs a trimesh.Trimesh or trimesh.Scene, got {type(tm).__name__}"
                " (a point cloud has no faces)"
            )
        if name is None:
            name = str(tm.metadata.get("name", "")) if isinstance(tm.metadata, dict) else ""
        return cls.from_arrays(
            np.asarray(tm.vertices), np.asarray(tm.faces), name=name, source_uri=source_uri,
            scale=scale, max_faces=max_faces, min_extent_m=min_extent_m, max_extent_m=max_extent_m,
        )

    @classmethod
    def load(
        cls,
        path: str | os.PathLike,
        *,
        max_faces: int = DEFAULT_MAX_FACES,
        max_file_bytes: int = DEFAULT_MAX_FILE_BYTES,
        name: str | None = None,
        scale: float = 1.0,
        min_extent_m: float = DEFAULT_MIN_EXTENT_M,
        max_extent_m: float = DEFAULT_MAX_EXTENT_M,
    ) -> "ObjectMesh":
        """Reads an OBJ, STL, PLY, GLB or OFF file through trimesh.

        The file size is checked before anything is read (:class:`MeshTooLargeError`
        names the size and the limit). A missing path, a directory, a non-regular
        file (a FIFO would block the reader), an unknown suffix or a file trimesh
        cannot parse raise :class:`FileFormatError` naming the path. Scenes (GLB,
        multi-object OBJ) are concatenated into one mesh; exactly coincident
        vertices are merged. ``name`` defaults to the file stem and
        ``source_uri`` is the file's absolute ``file://`` URI.
        """
        if isinstance(max_file_bytes, bool) or not isinstance(max_file_bytes, int) or max_file_bytes < 1:
            raise GenHOIError(f"max_file_bytes must be a positive int, got {max_file_bytes!r}")
        try:
            path = Path(path)
        except TypeError as err:
            raise FileFormatError(f"mesh path must be a str or os.PathLike, got {type(path).__name__}") from err
        if path.is_dir():
            raise FileFormatError(f"{path}: is a directory, not a mesh file")
        if not path.exists():
            raise FileFormatError(f"{path}: no such file")
        if not path.is_file():
            raise FileFormatError(f"{path}: not a regular file")
        suffix = path.suffix.lower()
        if suffix not in SUPPORTED_SUFFIXES:
            raise FileFormatError(
                f"{path}: unsupported mesh format {suffix or '(no suffix)'!r};"
                f" expected one of {', '.join(SUPPORTED_SUFFIXES)}"
            )
        size = path.stat().st_size
        if size > max_file_bytes:
            raise MeshTooLargeError(
                f"{path}: file is {size} bytes, over the limit of {max_file_bytes} bytes"
                " (raise max_file_bytes to accept it)"
            )

        import trimesh  # deferred: only the trimesh-facing constructors need it

        file_type = suffix[1:]
        try:
            loaded = trimesh.load(_text_safe_source(path, file_type), file_type=file_type, force="mesh",
                                  process=False)
        except Exception as err:  # trimesh raises ValueError, IndexError, JSON errors, ...
            raise FileFormatError(
                f"{path}: cannot parse as {file_type.upper()} ({type(err).__name__}: {err})"
            ) from err
        if not isinstance(loaded, trimesh.Trimesh):
            raise FileFormatError(
                f"{path}: parsed as {type(loaded).__name__}, not a triangle mesh (a point cloud?)"
            )
        label = f"mesh file {path}"
        vertices, faces = np.asarray(loaded.vertices), np.asarray(loaded.faces)
        _check_sizes(label, len(vertices), len(faces), max_faces)
        if len(vertices) == 0 or len(faces) == 0:
            raise EmptyMeshError(
                f"{label}: holds {len(vertices)} vertices and {len(faces)} faces;"
                " a mesh needs at least one triangle (empty, truncated, or a point cloud?)"
            )
        vertices = _as_vertex_array(vertices, label=label)
        vertices, faces = _merge_coincident_vertices(vertices, faces)
        return cls(
            vertices=vertices * _check_scale_factor(scale), faces=faces,
            name=path.stem if name is None else name, source_uri=path.resolve().as_uri(),
            max_faces=max_faces, min_extent_m=min_extent_m, max_extent_m=max_extent_m,
        )

    # ------------------------------------------------------------------ accessors

    @property
    def vertices(self) -> np.ndarray:
        """Read-only float64 ``(V, 3)`` vertex positions, metres."""
        return self._vertices

    @property
    def faces(self) -> np.ndarray:
        """Read-only int64 ``(F, 3)`` vertex indices of the triangles."""
        return self._faces

    @property
    def name(self) -> str:
        return self._name

    @property
    def source_uri(self) -> str:
        return self._source_uri

    @property
    def num_vertices(self) -> int:
        return len(self._vertices)

    @property
    def num_faces(self) -> int:
        return len(self._faces)

    @property
    def num_dropped_faces(self) -> int:
        """How many zero-area faces validation removed from the input."""
        return self._num_dropped_faces

    @property
    def extent(self) -> np.ndarray:
        """Side lengths ``(3,)`` of the axis-aligned bounding box, metres."""
        return self._cached("extent", lambda: np.ptp(self._vertices, axis=0))

    @property
    def max_extent(self) -> float:
        """Largest side of the axis-aligned bounding box, metres."""
        return float(self.extent.max())

    @property
    def bounds(self) -> np.ndarray:
        """``(2, 3)`` AABB corners ``[min, max]``, metres."""
        return np.stack([self._vertices.min(axis=0), self._vertices.max(axis=0)])

    @property
    def face_areas(self) -> np.ndarray:
        """Area of every face ``(F,)``, square metres."""
        return self._cached("face_areas", lambda: _triangle_areas(self._vertices, self._faces))

    @property
    def surface_area(self) -> float:
        """Total surface area, square metres."""
        return float(self.face_areas.sum())

    @property
    def is_watertight(self) -> bool:
        """True when the mesh is a closed, consistently oriented 2-manifold.

        Every directed edge appears exactly once and its reverse exactly once.
        This is stricter than "each edge has two faces": it also requires
        consistent winding, which the signed volume and centroid need.
        """
        return self._cached("is_watertight", lambda: _is_closed_oriented(self._faces, len(self._vertices)))

    @property
    def volume(self) -> float:
        """Volume in cubic metres.

        Exact enclosed volume (divergence theorem) when :attr:`is_watertight`;
        otherwise the volume of the convex hull of the vertices, an upper bound
        that stays meaningful for open scans (0 for a flat mesh).
        """
        return self._cached("volume", self._compute_volume)

    @property
    def sha256(self) -> str:
        """Hex SHA-256 of the canonical geometry bytes.

        Hashes a version tag, ``V`` and ``F`` as little-endian int64, the vertices
        as little-endian float64 (with ``-0.0`` folded into ``0.0``) and the faces
        as little-endian int64. ``name`` and ``source_uri`` are excluded, so the
        same geometry hashes the same wherever it came from; the value is stable
        across processes, platforms and numpy versions.
        """
        return self._cached("sha256", self._compute_sha256)

    def centroid(self) -> np.ndarray:
        """``(3,)`` centre of mass, metres.

        The volume centroid (uniform solid) when :attr:`is_watertight`, else the
        area-weighted surface centroid (uniform shell), which is defined for open
        meshes too.
        """
        return self._cached("centroid", self._compute_centroid).copy()

    # ------------------------------------------------------------------ derived meshes

    def scaled(self, factor: float) -> "ObjectMesh":
        """This mesh with every vertex multiplied by ``factor`` (finite, > 0)."""
        return self._derived(self._vertices * _check_scale_factor(factor))

    def scaled_to_extent(self, target_m: float) -> "ObjectMesh":
        """This mesh scaled uniformly so that its largest extent is ``target_m`` metres."""
        if isinstance(target_m, bool) or not isinstance(target_m, (int, float)) or not (
            math.isfinite(target_m) and target_m > 0
        ):
            raise MeshScaleError(f"target extent must be a finite positive number of metres, got {target_m!r}")
        return self.scaled(float(target_m) / self.max_extent)

    def transformed(self, rotation: Any, translation: Any) -> "ObjectMesh":
        """This mesh moved rigidly: ``v' = R @ v + t``.

        Args:
            rotation: ``(3, 3)`` proper rotation matrix (orthonormal, det +1).
            translation: ``(3,)`` translation, metres.
        """
        rot = np.asarray(rotation, dtype=np.float64)
        trans = np.asarray(translation, dtype=np.float64)
        if rot.shape != (3, 3) or trans.shape != (3,):
            raise GenHOIError(
                f"transformed needs rotation (3, 3) and translation (3,), got {rot.shape} and {trans.shape}"
            )
        if not (np.isfinite(rot).all() and np.isfinite(trans).all()):
            raise GenHOIError("transformed needs a finite rotation and translation")
        if (np.abs(rot.T @ rot - np.eye(3)).max() > _ROTATION_TOLERANCE
                or abs(np.linalg.det(rot) - 1.0) > _ROTATION_TOLERANCE):
            raise GenHOIError("rotation must be a proper rotation matrix (R^T R = I, det R = +1)")
        return self._derived(self._vertices @ rot.T + trans)

    def canonicalised(self) -> tuple["ObjectMesh", np.ndarray]:
        """This mesh centred at its :meth:`centroid`, and the removed offset.

        Returns ``(canonical, offset)`` with ``canonical.vertices + offset ==
        self.vertices`` (to rounding): ``offset`` is the centroid in this mesh's
        frame, metres. The orientation is unchanged. genhoi's object canonical
        frame (BPS, keypoints) is the frame of ``canonical``.
        """
        offset = self.centroid()
        return self._derived(self._vertices - offset), offset

    # ------------------------------------------------------------------ sampling

    def sample_surface(self, n: int, *, seed: int | np.random.Generator) -> np.ndarray:
        """``n`` points ``(n, 3)`` uniformly distributed over the surface area.

        A face is drawn with probability proportional to its area, then a
        uniform point inside it (folded barycentric sample). Uses only its own
        ``numpy.random.Generator`` built from ``seed``, so the result depends on
        nothing but ``(mesh, n, seed)``; trimesh's sampler uses global state.
        """
        n = _check_count("n", n, minimum=0)
        rng = np.random.default_rng(seed)
        cdf = np.cumsum(self.face_areas)
        # side="right" keeps a draw of exactly a boundary value off the lower face.
        face_idx = np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right")
        face_idx = np.minimum(face_idx, len(cdf) - 1)  # guards u * total == total
        r1, r2 = rng.random((2, n))
        fold = r1 + r2 > 1.0  # reflect into the triangle half of the unit square
        r1 = np.where(fold, 1.0 - r1, r1)
        r2 = np.where(fold, 1.0 - r2, r2)
        tri = self._vertices[self._faces[face_idx]]  # (n, 3, 3)
        a = tri[:, 0]
        return a + r1[:, None] * (tri[:, 1] - a) + r2[:, None] * (tri[:, 2] - a)

    def farthest_points(self, n: int, *, seed: int, oversample: int = 4) -> np.ndarray:
        """``n`` well-spread surface points ``(n, 3)``: FPS over ``n * oversample``
        area-weighted samples (the first FPS pick is sample 0, so the result is
        deterministic for a seed)."""
        from genhoi_core.geometry.pointops import farthest_point_sample

        n = _check_count("n", n, minimum=1)
        oversample = _check_count("oversample", oversample, minimum=1)
        candidates = self.sample_surface(n * oversample, seed=seed)
        idx = farthest_point_sample(torch.from_numpy(candidates)[None], n)[0]
        return candidates[idx.numpy()]

    # ------------------------------------------------------------------ queries

    def signed_distance(self, points: Any) -> Any:
        """Signed distance of ``points (..., 3)`` to the surface, negative inside.

        numpy (or list) in -> float64 numpy out; a torch tensor in -> a tensor of
        its dtype and device out, differentiable w.r.t. the points. See
        :func:`genhoi_core.geometry.sdf.signed_distance`.
        """
        from genhoi_core.geometry import sdf

        if isinstance(points, torch.Tensor):
            vertices = self._torch_vertices().to(device=points.device, dtype=points.dtype)
            faces = self._torch_faces().to(points.device)
            return sdf.signed_distance(points, vertices, faces)
        pts = torch.from_numpy(np.asarray(points, dtype=np.float64))
        return sdf.signed_distance(pts, self._torch_vertices(), self._torch_faces()).numpy()

    def to_trimesh(self) -> Any:
        """A fresh ``trimesh.Trimesh`` copy (``process=False``: no re-merging)."""
        import trimesh

        return trimesh.Trimesh(
            vertices=self._vertices.copy(), faces=self._faces.copy(), process=False,
            metadata={"name": self._name, "source_uri": self._source_uri},
        )

    def __repr__(self) -> str:
        ext = ", ".join(f"{e:.3g}" for e in self.extent)
        return (
            f"ObjectMesh(name={self._name!r}, vertices={self.num_vertices}, faces={self.num_faces},"
            f" extent_m=[{ext}], sha256={self.sha256[:12]}...)"
        )

    # ------------------------------------------------------------------ internals

    def _cached(self, key: str, compute):
        if key not in self._cache:
            self._cache[key] = compute()
        return self._cache[key]

    # torch warns on read-only numpy arrays (it cannot honour the flag), so the
    # tensors are built once, from copies.
    def _torch_vertices(self) -> torch.Tensor:
        return self._cached("torch_vertices", lambda: torch.from_numpy(self._vertices.copy()))

    def _torch_faces(self) -> torch.Tensor:
        return self._cached("torch_faces", lambda: torch.from_numpy(self._faces.copy()))

    def _derived(self, vertices: np.ndarray) -> "ObjectMesh":
        return ObjectMesh(
            vertices=vertices, faces=self._faces, name=self._name, source_uri=self._source_uri,
            max_faces=self._max_faces, min_extent_m=self._min_extent_m, max_extent_m=self._max_extent_m,
        )

    def _compute_sha256(self) -> str:
        digest = hashlib.sha256(_HASH_DOMAIN)
        digest.update(np.array([self.num_vertices, self.num_faces], dtype="<i8").tobytes())
        digest.update(np.ascontiguousarray(self._vertices + 0.0, dtype="<f8").tobytes())
        digest.update(np.ascontiguousarray(self._faces, dtype="<i8").tobytes())
        return digest.hexdigest()

    def _signed_tetra_volumes(self) -> tuple[np.ndarray, np.ndarray]:
        # Tetrahedra from a reference point inside the bounding box to each face;
        # a near-origin reference keeps the determinants well conditioned.
        ref = self._vertices.mean(axis=0)
        tri = self._vertices[self._faces] - ref
        vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0
        return vol, ref

    def _compute_volume(self) -> float:
        if self.is_watertight:
            vol, _ = self._signed_tetra_volumes()
            return float(abs(vol.sum()))
        from scipy.spatial import ConvexHull, QhullError

        try:
            return float(ConvexHull(self._vertices).volume)
        except QhullError:  # coplanar or collinear vertices: a flat mesh has no volume
            return 0.0

    def _compute_centroid(self) -> np.ndarray:
        if self.is_watertight:
            vol, ref = self._signed_tetra_volumes()
            total = vol.sum()
            if total != 0.0:
                tri = self._vertices[self._faces] - ref
                # A tetrahedron's centroid is the mean of its 4 corners (one is ref=0).
                return ref + (vol[:, None] * tri.sum(axis=1) / 4.0).sum(axis=0) / total
        areas = self.face_areas
        tri_centres = self._vertices[self._faces].mean(axis=1)
        return (areas[:, None] * tri_centres).sum(axis=0) / areas.sum()


# ---------------------------------------------------------------------- validation


def _label(name: str, source_uri: str) -> str:
    if name:
        return f"mesh {name!r}"
    if source_uri:
        return f"mesh from {source_uri}"
    return "mesh"


def _check_limits(max_faces: int, min_extent_m: float, max_extent_m: float) -> None:
    if isinstance(max_faces, bool) or not isinstance(max_faces, (int, np.integer)) or max_faces < 1:
        raise GenHOIError(f"max_faces must be a positive int, got {max_faces!r}")
    try:
        lo, hi = float(min_extent_m), float(max_extent_m)
    except (TypeError, ValueError) as err:
        raise GenHOIError(
            f"min_extent_m and max_extent_m must be numbers, got {min_extent_m!r}, {max_extent_m!r}"
        ) from err
    if not (lo >= 0.0 and hi > 0.0 and lo <= hi):  # hi may be inf to disable the check
        raise GenHOIError(f"need 0 <= min_extent_m <= max_extent_m and max_extent_m > 0, got {lo!r}, {hi!r}")


def _check_scale_factor(factor: Any) -> float:
    if isinstance(factor, bool) or not isinstance(factor, (int, float, np.floating, np.integer)):
        raise MeshScaleError(f"scale factor must be a number, got {type(factor).__name__}")
    factor = float(factor)
    if not (math.isfinite(factor) and factor > 0.0):
        raise MeshScaleError(f"scale factor must be finite and positive, got {factor!r}")
    return factor


def _check_count(what: str, value: Any, *, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise GenHOIError(f"{what} must be an int >= {minimum}, got {value!r}")
    return int(value)


def _text_safe_source(path: Path, file_type: str):
    """``path``, or for a text format that is not UTF-8, its bytes re-encoded from Latin-1.

    trimesh guesses other encodings with the optional ``charset_normalizer``
    package and fails without it; the numbers in an OBJ/OFF are ASCII, so a stray
    Latin-1 byte (a comment, a material name) decodes losslessly as Latin-1.
    """
    if file_type not in _TEXT_FORMATS:
        return str(path)
    data = path.read_bytes()
    try:
        data.decode("utf-8")
    except UnicodeDecodeError:
        return io.BytesIO(data.decode("latin-1").encode("utf-8"))
    return str(path)


def _length(values: Any) -> int:
    """Rows of an array-like without converting it (0 when it has no length)."""
    try:
        return len(values)
    except TypeError:
        return 0


def _check_sizes(label: str, num_vertices: int, num_faces: int, max_faces: int) -> None:
    if num_faces > max_faces:
        raise MeshTooLargeError(
            f"{label}: has {num_faces} faces, over the limit of {max_faces}"
            " (decimate it or raise max_faces)"
        )
    max_vertices = _VERTICES_PER_FACE * max_faces
    if num_vertices > max_vertices:
        raise MeshTooLargeError(
            f"{label}: has {num_vertices} vertices, over the limit of {max_vertices}"
            f" ({_VERTICES_PER_FACE} x max_faces)"
        )


def _as_vertex_array(vertices: Any, *, label: str) -> np.ndarray:
    try:
        arr = np.asarray(vertices, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise MeshError(f"{label}: vertices must be numeric (V, 3), got {type(vertices).__name__}") from err
    if arr.size == 0:
        raise EmptyMeshError(f"{label}: has 0 vertices; a mesh needs at least one triangle")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise MeshError(f"{label}: vertices must have shape (V, 3), got {arr.shape}")
    return arr


def _as_face_array(faces: Any, *, label: str) -> np.ndarray:
    arr = np.asarray(faces)
    if arr.size == 0:
        raise EmptyMeshError(f"{label}: has 0 faces; a mesh needs at least one triangle")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise MeshError(f"{label}: faces must have shape (F, 3) (triangles only), got {arr.shape}")
    if arr.dtype.kind not in "iu":
        raise MeshError(f"{label}: faces must be integer vertex indices, got dtype {arr.dtype}")
    if arr.dtype.kind == "u" and arr.size and arr.max() > np.iinfo(np.int64).max:
        raise MeshError(f"{label}: face index {arr.max()} does not fit int64")
    return arr.astype(np.int64)


def _validated_arrays(
    vertices: Any, faces: Any, *, label: str, max_faces: int, min_extent_m: float, max_extent_m: float,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Runs every check in a fixed order; returns (vertices, faces, num_dropped)."""
    if faces is None:
        raise EmptyMeshError(f"{label}: has vertices but no faces; a mesh needs at least one triangle")
    # Cheap size check first, before any conversion or per-face work.
    _check_sizes(label, _length(vertices), _length(faces), max_faces)
    vertices = _as_vertex_array(vertices, label=label).copy()
    faces = _as_face_array(faces, label=label)
    num_vertices, num_faces = len(vertices), len(faces)

    finite = np.isfinite(vertices)
    if not finite.all():
        bad_rows = np.flatnonzero(~finite.all(axis=1))
        n_nan = int(np.isnan(vertices).sum())
        n_inf = int(np.isinf(vertices).sum())
        raise NonFiniteMeshError(
            f"{label}: {len(bad_rows)} of {num_vertices} vertices have non-finite coordinates"
            f" ({n_nan} NaN, {n_inf} inf values), e.g. vertex {_examples(bad_rows)}"
        )

    out_of_range = (faces < 0) | (faces >= num_vertices)
    if out_of_range.any():
        bad_faces = np.flatnonzero(out_of_range.any(axis=1))
        first = bad_faces[0]
        raise MeshError(
            f"{label}: {len(bad_faces)} of {num_faces} faces index vertices outside [0, {num_vertices}),"
            f" e.g. face {first} = {faces[first].tolist()}"
        )

    vertices, faces = _drop_unreferenced(vertices, faces)
    extent = np.ptp(vertices, axis=0)
    largest = float(extent.max())
    if largest == 0.0:
        raise DegenerateMeshError(
            f"{label}: all {len(vertices)} referenced vertices coincide at {vertices[0].tolist()}"
        )

    areas = _triangle_areas(vertices, faces)
    repeated = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])
    degenerate = repeated | (areas <= _DEGENERATE_AREA_FRACTION * largest**2)
    num_dropped = int(degenerate.sum())
    if num_dropped == num_faces:
        raise DegenerateMeshError(
            f"{label}: all {num_faces} faces have zero area (repeated or collinear corners)"
        )
    if num_dropped:
        vertices, faces = _drop_unreferenced(vertices, faces[~degenerate])
        largest = float(np.ptp(vertices, axis=0).max())

    if not (min_extent_m <= largest <= max_extent_m):
        raise MeshScaleError(_scale_message(label, largest, min_extent_m, max_extent_m))
    # A flat mesh (one triangle, a single sheet) has no volume: no mass, no convex
    # hull for MuJoCo, nothing a hand can close around.
    centred = vertices - vertices.mean(axis=0)
    thinnest_axis = np.linalg.svd(centred, full_matrices=False)[2][-1]
    thickness = float(np.ptp(centred @ thinnest_axis))
    if thickness <= _FLAT_THICKNESS_FRACTION * largest:
        raise DegenerateMeshError(
            f"{label}: the mesh is flat ({thickness:.3g} m thick across {_format_length(largest)}); "
            "genhoi needs a solid object: give the surface a thickness"
        )
    return vertices, faces, num_dropped


def _examples(indices: np.ndarray) -> str:
    shown = ", ".join(str(i) for i in indices[:_MAX_EXAMPLES])
    return shown + (", ..." if len(indices) > _MAX_EXAMPLES else "")


def _format_length(metres: float) -> str:
    if metres >= 1.0:
        return f"{metres:.4g} m"
    if metres >= 0.01:
        return f"{metres * 100:.4g} cm"
    if metres >= 1e-3:
        return f"{metres * 1e3:.4g} mm"
    return f"{metres * 1e3:.2g} mm"


def _scale_message(label: str, extent: float, lo: float, hi: float) -> str:
    """Explains an implausible extent and suggests the conversion factor."""
    # A factor that lands the extent near the geometric middle of the range.
    middle = math.sqrt(lo * hi) if lo > 0 and math.isfinite(hi) else 0.3
    if extent > hi:
        fits = [(unit, f) for unit, f in _LARGE_UNIT_HINTS if lo <= extent * f <= hi]
        if fits:
            unit, factor = fits[0]
            guess = f"is the mesh in {unit}? scale by {factor:g}"
        else:
            factor = 10.0 ** round(math.log10(middle / extent))
            guess = f"is the mesh in other units? scale by {factor:g}"
        return (
            f"{label}: extent {extent:.4g} m (largest AABB side) is above the {hi:g} m"
            f" maximum for a movable object: {guess} (ObjectMesh.load(..., scale={factor:g})"
            f" or mesh.scaled({factor:g})), or raise max_extent_m"
        )
    factor = 10.0 ** round(math.log10(middle / extent))
    return (
        f"{label}: extent {extent:.4g} m ({_format_length(extent)}, largest AABB side) is below the"
        f" {lo:g} m minimum: is the mesh in metres? genhoi expects metres, and a"
        f" {_format_length(extent)} object is implausible; if it was exported in larger"
        f" units or scaled twice, scale by {factor:g} (ObjectMesh.load(..., scale={factor:g})"
        f" or mesh.scaled({factor:g})), or lower min_extent_m"
    )


# ---------------------------------------------------------------------- array helpers


def _triangle_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    tri = vertices[faces]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def _drop_unreferenced(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    used = np.zeros(len(vertices), dtype=bool)
    used[faces.ravel()] = True
    if used.all():
        return vertices, faces
    new_index = np.cumsum(used) - 1  # keeps the relative order of the kept vertices
    return vertices[used], new_index[faces]


def _merge_coincident_vertices(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merges bit-identical vertices, keeping first-occurrence order.

    Non-finite or out-of-range input is returned unchanged so that validation
    reports it instead of the merge hiding it.
    """
    faces_i = np.asarray(faces)
    if (not np.isfinite(vertices).all() or faces_i.ndim != 2 or faces_i.dtype.kind not in "iu"
            or faces_i.min() < 0 or faces_i.max() >= len(vertices)):
        return vertices, faces
    unique, first, inverse = np.unique(vertices + 0.0, axis=0, return_index=True, return_inverse=True)
    if len(unique) == len(vertices):
        return vertices, faces
    order = np.argsort(first)  # unique rows in order of first appearance
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return unique[order], rank[inverse.reshape(-1)][faces_i]


def _is_closed_oriented(faces: np.ndarray, num_vertices: int) -> bool:
    heads = faces.ravel()
    tails = np.roll(faces, -1, axis=1).ravel()  # directed edges a->b, b->c, c->a
    forward = np.sort(heads * num_vertices + tails)
    if len(forward) > 1 and (forward[1:] == forward[:-1]).any():
        return False  # a directed edge used twice: non-manifold or flipped face
    backward = np.sort(tails * num_vertices + heads)
    return bool(np.array_equal(forward, backward))
