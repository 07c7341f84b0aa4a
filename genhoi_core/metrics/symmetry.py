"""The rotational symmetry group of an object mesh, for symmetry-aware orientation errors.

A cylinder turned about its axis, or a square box turned by 90 degrees, looks
the same: O_obj against such a ground truth punishes a pose nobody could tell
apart. :func:`symmetry_group` finds, among candidate rotations about the mesh's
origin (a sequence's ``object_pos``; the canonical mesh's centroid), those that map the surface onto itself: the
24 axis-aligned rotations (a cube's group) and turns about the vertical axis in
``_YAW_STEP_DEG`` steps, each also flipped upside down. A candidate is kept
when surface samples moved by it lie, on average, within ``tolerance`` of the
unmoved surface. Continuous symmetries (a cylinder's axis) come out as the
discrete 10-degree subgroup, which bounds the error the discretisation adds
by about ``2*sqrt(2)*sin(5 deg) = 0.25`` of O_obj at worst, 0.12 on average.
"""

from __future__ import annotations

import itertools
from functools import lru_cache

import numpy as np

__all__ = ["MAX_GROUP_SIZE", "quarter_turn_floor", "quarter_turns", "symmetry_group"]

_YAW_STEP_DEG = 10.0  # deg; resolution of symmetries about the vertical axis
_SAMPLES = 800  # surface points moved by each candidate
_REFERENCE_SAMPLES = 20000  # surface points of the unmoved surface (~5 mm spacing on a 0.5 m box)
_TOLERANCE_FRACTION = 0.03  # of the largest extent: distance of moved samples to the surface...
_QUANTILE = 0.98  # ...at this quantile (a mean would overlook small parts such as a stool's legs)
_MIN_TOLERANCE_M = 0.003  # m; floor of the tolerance (the reference sampling spacing on small objects)


def _candidates() -> np.ndarray:
    mats = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            m[np.arange(3), perm] = signs
            if np.linalg.det(m) > 0:
                mats.append(m)
    flip = np.diag([1.0, -1.0, -1.0])  # upside down (180 deg about x)
    for deg in np.arange(_YAW_STEP_DEG, 360.0, _YAW_STEP_DEG):
        a = np.radians(deg)
        rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
        mats += [rz, rz @ flip]
    mats.append(flip)
    unique = []
    for m in mats:
        if not any(np.allclose(m, u, atol=1e-9) for u in unique):
            unique.append(m)
    ident = [i for i, m in enumerate(unique) if np.allclose(m, np.eye(3))]
    order = ident + [i for i in range(len(unique)) if i not in ident]
    return np.stack([unique[i] for i in order])


_CANDIDATES = _candidates()
MAX_GROUP_SIZE = len(_CANDIDATES)  # the most rotations :func:`symmetry_group` can return (a sphere's)


@lru_cache(maxsize=256)
def _group_cached(sha256: str, vertices_bytes: bytes, faces_bytes: bytes) -> np.ndarray:
    import trimesh
    from scipy.spatial import cKDTree

    vertices = np.frombuffer(vertices_bytes, np.float64).reshape(-1, 3)
    faces = np.frombuffer(faces_bytes, np.int64).reshape(-1, 3)
    tm = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    reference, _ = trimesh.sample.sample_surface(tm, _REFERENCE_SAMPLES, seed=0)
    moved_src, _ = trimesh.sample.sample_surface(tm, _SAMPLES, seed=1)
    tree = cKDTree(np.asarray(reference))
    src = np.asarray(moved_src)
    extent = float(np.ptp(vertices, axis=0).max())
    tolerance = max(_TOLERANCE_FRACTION * extent, _MIN_TOLERANCE_M)
    keep = []
    for s in _CANDIDATES:
        dist, _ = tree.query(src @ s.T)
        if float(np.quantile(dist, _QUANTILE)) <= tolerance:
            keep.append(s)
    return np.stack(keep)


def symmetry_group(mesh) -> np.ndarray:
    """``(G, 3, 3)`` rotations S (object frame, about its origin) with ``S @ surface ~ surface``.

    The identity comes first; G >= 1. Cached by the mesh's sha256.
    """
    v = np.ascontiguousarray(np.asarray(mesh.vertices, np.float64))
    f = np.ascontiguousarray(np.asarray(mesh.faces, np.int64))
    return _group_cached(str(getattr(mesh, "sha256", "")), v.tobytes(), f.tobytes())


def quarter_turns(group) -> list[int]:
    """The quarter turns about the vertical axis (0-3, in units of 90 degrees) that are in ``group``."""
    from genhoi_core.data.motion import rot_z

    group = np.asarray(group, np.float64)
    turns = rot_z(np.arange(4) * np.pi / 2)  # (4, 3, 3)
    distance = np.abs(group[None] - turns[:, None]).max(axis=(2, 3)).min(axis=1)  # to the nearest group element
    return [int(k) for k in np.flatnonzero(distance < 1e-6)]


def quarter_turn_floor(group) -> float:
    """The lowest expected O_obj of any predictor that cannot tell the object's quarter turns apart.

    The data generator draws the object's yaw relative to the body from the four approach sides
    (``data.interactions``: a multiple of 90 degrees, +-7 degrees) among those its extents allow.
    Sides that a quarter turn in ``group`` maps onto each other have the same extents, so they are
    equally likely, and they pose the same surface: nothing in the input tells them apart. Against
    an outcome drawn uniformly from those n sides the best guess is one of them, with expected
    ``||I - R_pred R_gt^T||_F`` of ``mean_q 2*sqrt(2)*|sin(q*45 deg)|`` over the n turns q:
    0 (n = 1), 1.41 (n = 2), 1.71 (n = 4). The +-7 degree jitter adds to it.
    """
    turns = quarter_turns(group)
    norm = [2.0 * np.sqrt(2.0) * abs(np.sin(q * np.pi / 4)) for q in turns]
    return float(np.mean(norm))
