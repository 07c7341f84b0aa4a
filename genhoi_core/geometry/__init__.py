"""Geometry utilities: meshes, point sampling and batched point operations.

* :mod:`.mesh`     -- :class:`ObjectMesh`, the one validated object-mesh type;
* :mod:`.pointops` -- batched FPS / KNN / gather / ball query (torch);
* :mod:`.bps`      -- Basis Point Set encoding of object geometry;
* :mod:`.rest_pose` -- how an object rests on the floor (its stable pose);
* :mod:`.sdf`      -- exact closest points, winding numbers, signed distances (torch).
"""

from genhoi_core.geometry.bps import bps_distances, bps_encode, default_basis, make_basis
from genhoi_core.geometry.mesh import (
    DEFAULT_MAX_EXTENT_M,
    DEFAULT_MAX_FACES,
    DEFAULT_MAX_FILE_BYTES,
    DEFAULT_MIN_EXTENT_M,
    SUPPORTED_SUFFIXES,
    ObjectMesh,
)
from genhoi_core.geometry.pointops import ball_query, farthest_point_sample, index_points, knn
from genhoi_core.geometry.sdf import closest_points_on_mesh, signed_distance, winding_number

__all__ = [
    "DEFAULT_MAX_EXTENT_M",
    "DEFAULT_MAX_FACES",
    "DEFAULT_MAX_FILE_BYTES",
    "DEFAULT_MIN_EXTENT_M",
    "SUPPORTED_SUFFIXES",
    "ObjectMesh",
    "ball_query",
    "bps_distances",
    "bps_encode",
    "closest_points_on_mesh",
    "default_basis",
    "farthest_point_sample",
    "index_points",
    "knn",
    "make_basis",
    "signed_distance",
    "winding_number",
]
