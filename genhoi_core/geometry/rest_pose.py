"""How an object rests on the floor: its own upright pose when that is stable, else its likeliest stable pose.

One rule for everything that puts an object on the floor: the data generator (a cross-dataset mesh is
turned into its rest pose before it is used), retrieval (the height the hands hold it at) and the
finishing stage (where it rests between contacts).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

_REST_LIFT = 0.001  # m; a resting object's lowest point sits this far above the floor (no initial contact impulse)
_SUPPORT_BAND = 0.005  # m; hull vertices this close to the lowest point form the support polygon
_STABILITY_MARGIN = 0.01  # m; the centre of mass must project this far inside the support polygon
_CACHE_SIZE = 64  # meshes whose rest pose is kept in memory (keyed by sha256)


@dataclass(frozen=True)
class RestGeometry:
    """How the object stands on the floor: a fixed tilt and the height of its origin."""

    tilt: np.ndarray  # (3, 3) canonical -> upright-on-floor rotation (yaw added per use)
    origin_height: float  # m; object origin z when standing on the floor
    half_height: float  # m; half the object's height in that pose


def is_stable(vertices: np.ndarray) -> bool:
    """Whether (V, 3) vertices, centre of mass at the origin, stand on the floor as they are: the origin
    projects at least ``_STABILITY_MARGIN`` inside the polygon of the vertices within ``_SUPPORT_BAND``
    of the lowest one."""
    low = vertices[:, 2].min()
    support = vertices[vertices[:, 2] <= low + _SUPPORT_BAND, :2]
    if len(support) < 3:
        return False
    try:
        from scipy.spatial import ConvexHull, QhullError

        hull = ConvexHull(support)
    except (ImportError, ValueError, QhullError):
        return False
    # Inside every edge's half-plane by the margin (equations: n . x + c <= 0 inside).
    centre = np.zeros(2)  # canonical meshes have their centre of mass at the origin
    return bool((hull.equations[:, :2] @ centre + hull.equations[:, 2] <= -_STABILITY_MARGIN).all())


_rest_cache: "OrderedDict[str, RestGeometry]" = OrderedDict()
_rest_lock = threading.Lock()  # held while one is computed: retrieval and the stage-3 thread share it


def rest_geometry(mesh) -> RestGeometry:
    """The object's resting tilt: its own upright pose when stable, else the likeliest stable pose.

    Cached by the mesh's sha256: retrieval needs it before stage 1 (the height the hands hold the
    object at) and finishing for every candidate; an unstable mesh costs up to ~1.5 s here.
    """
    with _rest_lock:
        cached = _rest_cache.get(mesh.sha256)
        if cached is None:
            cached = _rest_geometry_of(mesh)
            _rest_cache[mesh.sha256] = cached
            while len(_rest_cache) > _CACHE_SIZE:
                _rest_cache.popitem(last=False)
        else:
            _rest_cache.move_to_end(mesh.sha256)
        return cached


def _rest_geometry_of(mesh) -> RestGeometry:
    import trimesh

    hull = mesh.to_trimesh().convex_hull
    vertices = np.asarray(hull.vertices, np.float64)
    tilt = np.eye(3)
    if not is_stable(vertices):
        try:
            transforms, probabilities = trimesh.poses.compute_stable_poses(hull, n_samples=1)
            if len(transforms):
                tilt = np.asarray(transforms[int(np.argmax(probabilities))], np.float64)[:3, :3]
        except (ValueError, IndexError, np.linalg.LinAlgError):
            pass
    z = vertices @ tilt[2]
    return RestGeometry(tilt=tilt, origin_height=float(-z.min() + _REST_LIFT), half_height=float((z.max() - z.min()) / 2))
