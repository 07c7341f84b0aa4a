"""A sampled signed-distance grid of an object mesh, for fast approximate queries.

The exact SDF (:mod:`genhoi_core.geometry.sdf`) costs O(points x faces); the
finishing stage asks for thousands of body points per candidate, several times.
Sampling the exact SDF once per mesh on a regular grid around it and
interpolating trilinearly answers those queries in microseconds, with an error
of the order of the cell size near sharp features (about 1 cm at the default
resolution for a 0.5 m object), which is what a clearance estimate needs.
Far from the object the grid is clamped: points outside it read as "at least
the margin away".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRID_CELLS = 28  # samples along the longest side of the padded bounding box
GRID_MARGIN = 0.15  # m; padding around the object's bounding box
_CACHE_SIZE = 32  # meshes whose grids are kept (about 180 kB each)
_cache: dict[str, "GridSDF"] = {}


@dataclass(frozen=True)
class GridSDF:
    """Signed distance (m, negative inside) sampled on an axis-aligned grid in the object frame."""

    origin: np.ndarray  # (3,) m, the grid's lowest corner
    spacing: float  # m, cell size
    values: np.ndarray  # (nx, ny, nz) signed distances

    @classmethod
    def of_mesh(cls, mesh, *, cells: int = GRID_CELLS, margin: float = GRID_MARGIN) -> "GridSDF":
        lo, hi = np.asarray(mesh.bounds, np.float64)
        lo, hi = lo - margin, hi + margin
        spacing = float((hi - lo).max() / (cells - 1))
        counts = np.maximum(2, np.ceil((hi - lo) / spacing).astype(int) + 1)
        axes = [lo[i] + spacing * np.arange(counts[i]) for i in range(3)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        values = np.asarray(mesh.signed_distance(grid), np.float64).reshape(*counts)
        return cls(origin=lo, spacing=spacing, values=values)

    def with_convex_pieces(self, planes) -> "GridSDF":
        """This grid, negative also inside any of the convex pieces (per piece an (F, 4) array of outward
        face planes ``n . x + d``, unit n, <= 0 inside): there it reads the deeper of the two depths.

        A physics check that collides with convex pieces sees a hand between a stool's legs (inside the
        piece around them, outside the mesh) as penetrating; a grid with the pieces in it sees the same.
        Outside every piece the mesh's distance stays as it is.
        """
        if not len(planes):
            return self
        shape = self.values.shape
        axes = [self.origin[i] + self.spacing * np.arange(shape[i]) for i in range(3)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        # Per piece the largest face-plane distance: exact inside a convex piece, a lower bound outside.
        piece = np.min([(grid @ p[:, :3].T + p[:, 3]).max(axis=1) for p in planes], axis=0).reshape(shape)
        values = np.where(piece < 0.0, np.minimum(self.values, piece), self.values)
        return GridSDF(origin=self.origin, spacing=self.spacing, values=values)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Signed distances of (..., 3) object-frame points (m)."""
        from scipy.ndimage import map_coordinates

        points = np.asarray(points, np.float64)
        coords = ((points.reshape(-1, 3) - self.origin) / self.spacing).T
        out = map_coordinates(self.values, coords, order=1, mode="nearest")
        return out.reshape(points.shape[:-1])


def grid_sdf_of(mesh) -> GridSDF:
    """:meth:`GridSDF.of_mesh` with the default resolution, cached by the mesh's sha256."""
    key = mesh.sha256
    if key not in _cache:
        if len(_cache) >= _CACHE_SIZE:
            _cache.pop(next(iter(_cache)))
        _cache[key] = GridSDF.of_mesh(mesh)
    return _cache[key]
