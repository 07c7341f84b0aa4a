"""Object library for the procedural HOI generator, and its splits.

Three splits, disjoint by construction (tests/test_objects.py checks it):

* ``seen`` -- procedural categories used for training: box, cylinder, pole,
  chair, table, ball, tray.
* ``unseen`` -- procedural categories held out entirely from training:
  suitcase, stool, trashcan, lamp.
* ``cross_dataset`` -- meshes nobody in this project made, from the pybullet_data
  package: table, tray, teddy, duck, jenga, lego and ``random_urdfs/000``..``499``
  (never 500 or above: that half stays untouched), each scaled uniformly so its
  largest extent is 0.2-0.6 m.

Procedural objects are unions of primitives (boxes, cylinders, spheres,
capsules) in metres, built around their centroid (the canonical frame of
:meth:`ObjectMesh.canonicalised`), z up, resting on their bottom. Each keeps the
primitives so its signed distance is analytic (min over parts) and exact
outside; cross-dataset objects use the mesh SDF. Every object carries surface
grasp candidates (points with outward normals) that the interaction planner
filters by side, height and approach direction, so unseen shapes need no
hand-made grasps.
"""

from __future__ import annotations

import hashlib
import os
import re
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from genhoi_core.errors import GenHOIError


class UnusableObjectError(GenHOIError):
    """A library object whose mesh file cannot be used (no faces)."""


SEEN_CATEGORIES = ("box", "cylinder", "pole", "chair", "table", "ball", "tray")
UNSEEN_CATEGORIES = ("suitcase", "stool", "trashcan", "lamp")
CROSS_DATASET_NAMED = {  # name -> (path under pybullet_data, urdf or obj, nouns)
    "pb_table": ("table/table.urdf", ("table", "small table", "side table")),
    "pb_tray": ("tray/tray.urdf", ("tray", "serving tray", "flat tray")),
    "pb_teddy": ("teddy_vhacd.urdf", ("teddy bear", "stuffed bear", "toy bear")),
    "pb_duck": ("duck_vhacd.urdf", ("rubber duck", "toy duck", "duck")),
    "pb_jenga": ("jenga/jenga.urdf", ("wooden block", "jenga block", "plank")),
    "pb_lego": ("lego/lego.urdf", ("lego brick", "toy brick", "brick")),
}
RANDOM_URDF_COUNT = 500  # random_urdfs/000 .. 499 only; >= 500 are never used
INSTANCES_PER_CATEGORY = 12  # procedural instances per category: <category>_00 .. _11
CROSS_EXTENT_RANGE = (0.2, 0.6)  # m, largest extent of a rescaled cross-dataset object
SPLITS = ("seen", "unseen", "cross_dataset")
_CROSS_LARGE_EXTENT = 0.4  # m; a rescaled cross-dataset object above this counts as large
_MIN_PUSH_HEIGHT = 0.3  # m; lower objects are not pushed or dragged

INTERACTIONS_LARGE = ("lift_put_down", "lift_carry", "push", "pull", "rotate")
INTERACTIONS_SMALL = ("lift_put_down", "lift_carry", "pick_place")


# --- primitives (analytic SDF, surface samples with normals, mesh) -------------------

@dataclass(frozen=True)
class Box:
    center: tuple
    half: tuple

    def sdf(self, p):
        q = np.abs(p - np.asarray(self.center)) - np.asarray(self.half)
        return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)

    def area(self):
        x, y, z = 2 * np.asarray(self.half)
        return 2 * (x * y + y * z + x * z)

    def sample(self, n, rng):
        h = np.asarray(self.half)
        areas = np.array([h[1] * h[2], h[1] * h[2], h[0] * h[2], h[0] * h[2], h[0] * h[1], h[0] * h[1]])
        face = rng.choice(6, size=n, p=areas / areas.sum())
        axis = face // 2
        sign = np.where(face % 2 == 0, 1.0, -1.0)
        u = rng.uniform(-1, 1, (n, 3)) * h
        u[np.arange(n), axis] = sign * h[axis]
        normal = np.zeros((n, 3))
        normal[np.arange(n), axis] = sign
        return u + np.asarray(self.center), normal

    def mesh(self):
        import trimesh

        m = trimesh.creation.box(extents=2 * np.asarray(self.half))
        m.apply_translation(self.center)
        return m


@dataclass(frozen=True)
class Cylinder:
    center: tuple
    radius: float
    half_height: float
    axis: int = 2

    def _local(self, p):
        q = p - np.asarray(self.center)
        a = self.axis
        others = [i for i in range(3) if i != a]
        return q[..., a], q[..., others]

    def sdf(self, p):
        h, r2 = self._local(p)
        d = np.stack([np.linalg.norm(r2, axis=-1) - self.radius, np.abs(h) - self.half_height], -1)
        return np.linalg.norm(np.maximum(d, 0.0), axis=-1) + np.minimum(d.max(axis=-1), 0.0)

    def area(self):
        return 2 * np.pi * self.radius * 2 * self.half_height + 2 * np.pi * self.radius ** 2

    def sample(self, n, rng):
        side = 2 * np.pi * self.radius * 2 * self.half_height
        cap = np.pi * self.radius ** 2
        kind = rng.choice(3, size=n, p=np.array([side, cap, cap]) / (side + 2 * cap))
        th = rng.uniform(0, 2 * np.pi, n)
        rad = np.where(kind == 0, self.radius, self.radius * np.sqrt(rng.uniform(0, 1, n)))
        h = np.where(kind == 0, rng.uniform(-1, 1, n) * self.half_height,
                     np.where(kind == 1, self.half_height, -self.half_height))
        a = self.axis
        others = [i for i in range(3) if i != a]
        p = np.zeros((n, 3))
        p[:, a] = h
        p[:, others[0]] = rad * np.cos(th)
        p[:, others[1]] = rad * np.sin(th)
        nrm = np.zeros((n, 3))
        nrm[:, others[0]] = np.where(kind == 0, np.cos(th), 0.0)
        nrm[:, others[1]] = np.where(kind == 0, np.sin(th), 0.0)
        nrm[:, a] = np.where(kind == 1, 1.0, np.where(kind == 2, -1.0, 0.0))
        return p + np.asarray(self.center), nrm

    def mesh(self):
        import trimesh

        m = trimesh.creation.cylinder(radius=self.radius, height=2 * self.half_height, sections=40)
        if self.axis == 0:
            m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
        elif self.axis == 1:
            m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
        m.apply_translation(self.center)
        return m


@dataclass(frozen=True)
class Sphere:
    center: tuple
    radius: float

    def sdf(self, p):
        return np.linalg.norm(p - np.asarray(self.center), axis=-1) - self.radius

    def area(self):
        return 4 * np.pi * self.radius ** 2

    def sample(self, n, rng):
        d = rng.normal(size=(n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return np.asarray(self.center) + self.radius * d, d

    def mesh(self):
        import trimesh

        m = trimesh.creation.icosphere(subdivisions=3, radius=self.radius)
        m.apply_translation(self.center)
        return m


@dataclass(frozen=True)
class Capsule:
    a: tuple
    b: tuple
    radius: float

    def sdf(self, p):
        a, b = np.asarray(self.a), np.asarray(self.b)
        ab = b - a
        t = np.clip(((p - a) @ ab) / max(ab @ ab, 1e-12), 0.0, 1.0)
        return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1) - self.radius

    def area(self):
        length = float(np.linalg.norm(np.asarray(self.b) - np.asarray(self.a)))
        return 2 * np.pi * self.radius * length + 4 * np.pi * self.radius ** 2

    def sample(self, n, rng):
        a, b = np.asarray(self.a), np.asarray(self.b)
        d = rng.normal(size=(n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        axis = (b - a) / np.linalg.norm(b - a)
        along = d @ axis
        length = np.linalg.norm(b - a)
        on_side = rng.uniform(0, 1, n) < (2 * length) / (2 * length + 4 * self.radius)
        d_side = d - along[:, None] * axis
        d_side /= np.maximum(np.linalg.norm(d_side, axis=1, keepdims=True), 1e-9)
        t = rng.uniform(0, 1, n)
        p_side = a + t[:, None] * (b - a) + self.radius * d_side
        p_cap = np.where((along >= 0)[:, None], b, a) + self.radius * d
        p = np.where(on_side[:, None], p_side, p_cap)
        nrm = np.where(on_side[:, None], d_side, d)
        return p, nrm

    def mesh(self):
        import trimesh

        a, b = np.asarray(self.a), np.asarray(self.b)
        length = float(np.linalg.norm(b - a))
        m = trimesh.creation.capsule(height=length, radius=self.radius, count=[16, 16])
        z = np.array([0, 0, 1.0])
        axis = (b - a) / length
        rot = trimesh.geometry.align_vectors(z, axis)
        m.apply_transform(rot)
        m.apply_translation((a + b) / 2)
        return m


def _shifted(part, offset):
    o = np.asarray(offset)
    if isinstance(part, Box):
        return Box(tuple(np.asarray(part.center) - o), part.half)
    if isinstance(part, Cylinder):
        return Cylinder(tuple(np.asarray(part.center) - o), part.radius, part.half_height, part.axis)
    if isinstance(part, Sphere):
        return Sphere(tuple(np.asarray(part.center) - o), part.radius)
    if isinstance(part, Capsule):
        return Capsule(tuple(np.asarray(part.a) - o), tuple(np.asarray(part.b) - o), part.radius)
    raise TypeError(part)


# --- the library object ------------------------------------------------------------------

@dataclass
class GraspSpec:
    """How the planner grasps an object (all heights as fractions of the object height)."""

    two_hand: str = "side"  # "side": palms on opposite lateral faces; "top": palms down on the top
    two_hand_band: tuple = (0.3, 0.8)
    one_hand: str | None = "top"  # "top", "side" or None (too big for one hand)
    one_hand_band: tuple = (0.0, 1.0)
    push_band: tuple = (0.45, 0.9)  # near-face height band for pushing


@dataclass
class LibraryObject:
    """One object instance: canonical mesh (centred, z up, metres) and what the planner needs."""

    name: str
    category: str
    split: str
    uri: str
    mesh: object  # ObjectMesh, canonical (centroid at the origin)
    nouns: tuple
    mass: str  # "small" or "large"
    grasp: GraspSpec
    base_interactions: tuple  # of the first six types, from the category tables below
    parts: tuple | None = None  # analytic primitives in the canonical frame (procedural objects)
    _cache: dict = field(default_factory=dict, repr=False)
    interactions: tuple = field(init=False)  # every registered type whose ``supports`` accepts this object

    def __post_init__(self):
        from genhoi_core.data.types import get_type, interaction_names

        # base types first, in the category table's order (the generator draws by index into this)
        order = tuple(self.base_interactions) + tuple(n for n in interaction_names() if n not in self.base_interactions)
        self.interactions = tuple(n for n in order if get_type(n).supports(self))

    @property
    def vertices(self) -> np.ndarray:
        return np.asarray(self.mesh.vertices)

    @property
    def extent(self) -> np.ndarray:
        return np.ptp(self.vertices, axis=0)

    def sdf(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (m, negative inside) of canonical-frame points.

        Procedural objects: min over the analytic primitives (exact outside).
        Mesh objects: exact distance to the triangles, sign from a numpy
        generalised winding number (same rule as geometry.sdf, faster on CPU).
        """
        points = np.asarray(points, np.float64)
        if self.parts:
            return np.min([p.sdf(points) for p in self.parts], axis=0)
        from genhoi_core.geometry import sdf as _sdf

        shape = points.shape[:-1]
        pts = points.reshape(-1, 3)
        import torch

        _, dist, _ = _sdf.closest_points_on_mesh(torch.from_numpy(pts.copy()), self._torch_mesh()[0],
                                                 self._torch_mesh()[1])
        dist = dist.numpy()
        v = self.vertices
        lo, hi = v.min(0), v.max(0)
        in_box = np.all((pts >= lo) & (pts <= hi), axis=1)
        inside = np.zeros(len(pts), bool)
        if in_box.any():
            inside[in_box] = np.abs(winding_number(pts[in_box], v, np.asarray(self.mesh.faces))) > 0.5
        return np.where(inside, -dist, dist).reshape(shape)

    def _torch_mesh(self):
        if "torch" not in self._cache:
            import torch

            self._cache["torch"] = (torch.from_numpy(self.vertices.copy()),
                                    torch.from_numpy(np.asarray(self.mesh.faces).copy()))
        return self._cache["torch"]

    def rest_height(self, rot: np.ndarray) -> float:
        """Centroid height that puts the lowest vertex on the floor for orientation ``rot``."""
        return float(-(self.vertices @ np.asarray(rot).T)[:, 2].min())

    def candidates(self) -> tuple[np.ndarray, np.ndarray]:
        """(M, 3) surface points and (M, 3) outward unit normals (canonical frame), cached."""
        if "cand" not in self._cache:
            self._cache["cand"] = self._make_candidates()
        return self._cache["cand"]

    def _make_candidates(self, n: int = 1500):
        if not self.parts:
            n = 700  # mesh SDF probes are brute force: keep them few
        rng = np.random.default_rng(int(hashlib.sha256(self.name.encode()).hexdigest()[:8], 16))
        if self.parts:
            areas = np.array([p.area() for p in self.parts])
            counts = np.maximum(8, np.round(n * areas / areas.sum()).astype(int))
            pts, nrm = zip(*[p.sample(int(c), rng) for p, c in zip(self.parts, counts)])
            pts, nrm = np.concatenate(pts), np.concatenate(nrm)
            on_surface = np.abs(self.sdf(pts)) < 1e-4
            return pts[on_surface], nrm[on_surface]
        v = self.vertices
        f = np.asarray(self.mesh.faces)
        tri = v[f]
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area = np.linalg.norm(cross, axis=1)
        keep = area > 1e-12
        face = rng.choice(np.nonzero(keep)[0], size=n, p=area[keep] / area[keep].sum())
        r1, r2 = rng.random((2, n))
        fold = r1 + r2 > 1
        r1, r2 = np.where(fold, 1 - r1, r1), np.where(fold, 1 - r2, r2)
        t = tri[face]
        pts = t[:, 0] + r1[:, None] * (t[:, 1] - t[:, 0]) + r2[:, None] * (t[:, 2] - t[:, 0])
        nrm = cross[face] / area[face, None]
        # Face winding gives the outward side (normals were fixed at load time); grasps whose
        # normal still points inward fail the planner's SDF validation and are skipped.
        return pts, nrm


def winding_number(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray, chunk: int = 128) -> np.ndarray:
    """Generalised winding number (Jacobson et al. 2013) of (P, 3) points, numpy, chunked over points."""
    tri = vertices[faces]  # (F, 3, 3)
    out = np.empty(len(points))
    for i in range(0, len(points), chunk):
        d = tri[None] - points[i:i + chunk, None, None, :]  # (p, F, 3, 3)
        a, b, c = d[..., 0, :], d[..., 1, :], d[..., 2, :]
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        num = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
        den = la * lb * lc + np.einsum("pfi,pfi->pf", a, b) * lc + np.einsum("pfi,pfi->pf", b, c) * la \
            + np.einsum("pfi,pfi->pf", c, a) * lb
        out[i:i + chunk] = np.arctan2(num, den).sum(axis=1) / (2 * np.pi)
    return out


# --- procedural categories ---------------------------------------------------------------

def _u(rng, lo, hi):
    return float(rng.uniform(lo, hi))


def _build_parts(category: str, rng) -> tuple[list, dict]:
    """Primitives (z up, bottom at z=0) and per-instance attributes for one category."""
    info: dict = {}
    if category == "box":
        w, d, h = _u(rng, 0.15, 0.6), _u(rng, 0.15, 0.5), _u(rng, 0.12, 0.55)
        parts = [Box((0, 0, h / 2), (d / 2, w / 2, h / 2))]
        info["small"] = max(w, d, h) < 0.32
        info["nouns"] = ("box", "small box", "cardboard box") if info["small"] else ("box", "large box", "crate")
    elif category == "cylinder":
        r, h = _u(rng, 0.06, 0.22), _u(rng, 0.15, 0.6)
        parts = [Cylinder((0, 0, h / 2), r, h / 2)]
        info["small"] = r < 0.11 and h < 0.4
        info["nouns"] = ("cylinder", "canister", "round container") if info["small"] else (
            "cylinder", "drum", "large round container")
    elif category == "pole":
        r, length = _u(rng, 0.015, 0.03), _u(rng, 0.8, 1.5)
        parts = [Cylinder((0, 0, r), r, length / 2, axis=0)]
        info["small"] = True
        info["nouns"] = ("pole", "bar", "long stick")
    elif category == "chair":
        w, d, sh = _u(rng, 0.38, 0.5), _u(rng, 0.38, 0.5), _u(rng, 0.4, 0.48)
        st, leg, bh, bt = _u(rng, 0.03, 0.05), _u(rng, 0.03, 0.045), _u(rng, 0.32, 0.48), _u(rng, 0.03, 0.05)
        parts = [Box((0, 0, sh - st / 2), (d / 2, w / 2, st / 2))]
        for sx in (-1, 1):
            for sy in (-1, 1):
                parts.append(Box((sx * (d / 2 - leg / 2), sy * (w / 2 - leg / 2), (sh - st) / 2),
                                 (leg / 2, leg / 2, (sh - st) / 2)))
        parts.append(Box((-d / 2 + bt / 2, 0, sh + bh / 2), (bt / 2, w / 2, bh / 2)))
        info["small"] = False
        info["nouns"] = ("chair", "wooden chair", "dining chair")
    elif category == "table":
        w, d, h, t, leg = _u(rng, 0.6, 1.0), _u(rng, 0.45, 0.7), _u(rng, 0.5, 0.75), _u(rng, 0.03, 0.05), \
            _u(rng, 0.04, 0.06)
        parts = [Box((0, 0, h - t / 2), (w / 2, d / 2, t / 2))]
        for sx in (-1, 1):
            for sy in (-1, 1):
                parts.append(Box((sx * (w / 2 - leg / 2 - 0.02), sy * (d / 2 - leg / 2 - 0.02), (h - t) / 2),
                                 (leg / 2, leg / 2, (h - t) / 2)))
        info["small"] = False
        info["nouns"] = ("table", "small table", "wooden table")
    elif category == "ball":
        r = _u(rng, 0.08, 0.16)
        parts = [Sphere((0, 0, r), r)]
        info["small"] = True
        info["nouns"] = ("ball", "round ball", "football") if r < 0.13 else ("ball", "big ball", "exercise ball")
    elif category == "tray":
        w, d, t = _u(rng, 0.3, 0.5), _u(rng, 0.22, 0.38), _u(rng, 0.015, 0.03)
        parts = [Box((0, 0, t / 2), (d / 2, w / 2, t / 2))]
        info["small"] = True
        info["nouns"] = ("tray", "flat tray", "board")
    elif category == "suitcase":
        w, d, h = _u(rng, 0.35, 0.5), _u(rng, 0.18, 0.28), _u(rng, 0.5, 0.7)
        hl, hr, hz = _u(rng, 0.12, 0.16), _u(rng, 0.01, 0.015), _u(rng, 0.05, 0.07)
        parts = [Box((0, 0, h / 2), (d / 2, w / 2, h / 2)),
                 Capsule((0, -hl / 2, h + hz), (0, hl / 2, h + hz), hr)]
        for sy in (-1, 1):
            parts.append(Box((0, sy * hl / 2, h + hz / 2), (0.012, 0.012, hz / 2)))
        info["small"] = False
        info["nouns"] = ("suitcase", "luggage", "travel case")
    elif category == "stool":
        r, h, t = _u(rng, 0.14, 0.2), _u(rng, 0.4, 0.65), _u(rng, 0.03, 0.05)
        lr, n_legs = _u(rng, 0.015, 0.022), int(rng.integers(3, 5))
        parts = [Cylinder((0, 0, h - t / 2), r, t / 2)]
        for k in range(n_legs):
            a = 2 * np.pi * k / n_legs + 0.3
            parts.append(Cylinder((0.7 * r * np.cos(a), 0.7 * r * np.sin(a), (h - t) / 2), lr, (h - t) / 2))
        info["small"] = True
        info["nouns"] = ("stool", "bar stool", "small stool")
    elif category == "trashcan":
        r, h = _u(rng, 0.14, 0.25), _u(rng, 0.35, 0.7)
        parts = [Cylinder((0, 0, (h - 0.03) / 2), r, (h - 0.03) / 2), Cylinder((0, 0, h - 0.015), r + 0.012, 0.015)]
        info["small"] = False
        info["nouns"] = ("trash can", "bin", "garbage can")
    elif category == "lamp":
        br, bt = _u(rng, 0.1, 0.15), _u(rng, 0.025, 0.04)
        pr, ph = _u(rng, 0.012, 0.02), _u(rng, 0.7, 1.1)
        sr, sh = _u(rng, 0.12, 0.18), _u(rng, 0.15, 0.25)
        parts = [Cylinder((0, 0, bt / 2), br, bt / 2), Cylinder((0, 0, bt + ph / 2), pr, ph / 2),
                 Cylinder((0, 0, bt + ph + sh / 2), sr, sh / 2)]
        info["small"] = True
        info["nouns"] = ("lamp", "floor lamp", "standing lamp")
    else:
        raise GenHOIError(f"unknown object category {category!r}")
    return parts, info


_GRASP = {
    "box": GraspSpec("side", (0.3, 0.8), "top"),
    "cylinder": GraspSpec("side", (0.3, 0.8), "top"),
    "pole": GraspSpec("top", (0.0, 1.0), "top"),
    "chair": GraspSpec("side", (0.6, 1.0), None, push_band=(0.7, 1.0)),
    "table": GraspSpec("side", (0.85, 1.0), None, push_band=(0.85, 1.0)),
    "ball": GraspSpec("side", (0.3, 0.7), "top"),
    "tray": GraspSpec("top", (0.0, 1.0), "top"),
    "suitcase": GraspSpec("side", (0.35, 0.8), "top", push_band=(0.5, 0.85)),
    "stool": GraspSpec("side", (0.85, 1.0), "top", push_band=(0.85, 1.0)),
    "trashcan": GraspSpec("side", (0.5, 0.9), None),
    "lamp": GraspSpec("side", (0.45, 0.7), "side", one_hand_band=(0.45, 0.7)),
}
_CATEGORY_INTERACTIONS = {
    "box": None,  # by size
    "cylinder": None,
    "pole": ("lift_put_down", "lift_carry", "pick_place", "rotate"),
    "chair": INTERACTIONS_LARGE,
    "table": INTERACTIONS_LARGE,
    "ball": INTERACTIONS_SMALL,
    "tray": ("lift_put_down", "lift_carry", "pick_place", "rotate"),
    "suitcase": INTERACTIONS_LARGE + ("pick_place",),
    "stool": INTERACTIONS_LARGE + ("pick_place",),
    "trashcan": INTERACTIONS_LARGE,
    "lamp": ("lift_put_down", "lift_carry", "pick_place"),
}


def _seed_of(name: str) -> int:
    return int(hashlib.sha256(name.encode()).hexdigest()[:12], 16)


def _to_object_mesh(vertices, faces, name, uri):
    from genhoi_core.geometry.mesh import ObjectMesh

    return ObjectMesh.from_arrays(vertices, faces, name=name, source_uri=uri)


@lru_cache(maxsize=None)
def procedural_object(category: str, index: int) -> LibraryObject:
    """The procedural instance ``<category>_<index:02d>`` (deterministic, cached)."""
    import trimesh

    if category in SEEN_CATEGORIES:
        split = "seen"
    elif category in UNSEEN_CATEGORIES:
        split = "unseen"
    else:
        raise GenHOIError(f"unknown procedural category {category!r}; valid: "
                          f"{', '.join(SEEN_CATEGORIES + UNSEEN_CATEGORIES)}")
    if not 0 <= index < INSTANCES_PER_CATEGORY:
        raise GenHOIError(f"instance index must be in [0, {INSTANCES_PER_CATEGORY}), got {index}")
    name = f"{category}_{index:02d}"
    uri = f"genhoi://library/{name}"
    rng = np.random.default_rng(_seed_of(name))
    parts, info = _build_parts(category, rng)
    tm = trimesh.util.concatenate([p.mesh() for p in parts])
    raw = _to_object_mesh(tm.vertices, tm.faces, name, uri)
    mesh, offset = raw.canonicalised()
    parts = tuple(_shifted(p, offset) for p in parts)
    small = bool(info["small"])
    inter = _CATEGORY_INTERACTIONS[category]
    if inter is None:
        inter = INTERACTIONS_SMALL + ("rotate",) if small else INTERACTIONS_LARGE
    if mesh.extent[2] < _MIN_PUSH_HEIGHT:  # too low to push/drag without crawling
        inter = tuple(i for i in inter if i not in ("push", "pull"))
    grasp = _GRASP[category]
    if not small and grasp.one_hand is not None and "pick_place" not in inter:
        grasp = GraspSpec(grasp.two_hand, grasp.two_hand_band, None, grasp.one_hand_band, grasp.push_band)
    return LibraryObject(name=name, category=category, split=split, uri=uri, mesh=mesh, nouns=info["nouns"],
                         mass="small" if small else "large", grasp=grasp, base_interactions=tuple(inter), parts=parts)


# --- cross-dataset objects (pybullet_data) --------------------------------------------------

def pybullet_data_path() -> str:
    import pybullet_data

    return pybullet_data.getDataPath()


def _parse_urdf_visuals(urdf_path: str):
    """(mesh_path or box size, scale (3,), xyz, rpy) for each <visual> of a URDF."""
    text = open(urdf_path, encoding="utf-8", errors="replace").read()
    out = []
    for vis in re.findall(r"<visual>(.*?)</visual>", text, flags=re.S):
        origin = re.search(r"<origin([^>]*)/>", vis)
        xyz = rpy = np.zeros(3)
        if origin:
            m = re.search(r'xyz="([^"]*)"', origin.group(1))
            xyz = np.array([float(v) for v in m.group(1).split()]) if m else np.zeros(3)
            m = re.search(r'rpy="([^"]*)"', origin.group(1))
            rpy = np.array([float(v) for v in m.group(1).split()]) if m else np.zeros(3)
        mesh = re.search(r'<mesh\s+filename="([^"]+)"(?:\s+scale="([^"]+)")?', vis)
        if mesh:
            scale = np.array([float(v) for v in mesh.group(2).split()]) if mesh.group(2) else np.ones(3)
            out.append((os.path.join(os.path.dirname(urdf_path), mesh.group(1)), scale, xyz, rpy))
    return out


def _load_urdf_mesh(urdf_path: str):
    import trimesh

    pieces = []
    for path, scale, xyz, rpy in _parse_urdf_visuals(urdf_path):
        m = trimesh.load(path, force="mesh", process=True)
        m.apply_scale(scale)
        tf = trimesh.transformations.euler_matrix(*rpy, axes="sxyz")
        tf[:3, 3] = xyz
        m.apply_transform(tf)
        pieces.append(m)
    pieces = [m for m in pieces if len(m.faces)]
    if not pieces:  # random_urdfs/168 loads as an empty mesh
        raise UnusableObjectError(f"{urdf_path} has no mesh visuals with faces")
    return trimesh.util.concatenate(pieces)


def cross_dataset_names() -> tuple[str, ...]:
    return tuple(CROSS_DATASET_NAMED) + tuple(f"pb_random_{i:03d}" for i in range(RANDOM_URDF_COUNT))


@lru_cache(maxsize=None)
def cross_dataset_object(name: str) -> LibraryObject:
    """A pybullet_data object, scaled so its largest extent is in CROSS_EXTENT_RANGE (cached)."""
    root = pybullet_data_path()
    if name in CROSS_DATASET_NAMED:
        rel, nouns = CROSS_DATASET_NAMED[name]
    else:
        m = re.fullmatch(r"pb_random_(\d{3})", name)
        if not m:
            raise GenHOIError(f"unknown cross-dataset object {name!r}")
        idx = int(m.group(1))
        if not 0 <= idx < RANDOM_URDF_COUNT:
            raise GenHOIError(f"random_urdfs index must be < {RANDOM_URDF_COUNT}, got {idx}")
        rel, nouns = f"random_urdfs/{idx:03d}/{idx:03d}.urdf", ("object", "odd-shaped object", "item")
    path = os.path.join(root, rel)
    tm = _load_urdf_mesh(path)
    rng = np.random.default_rng(_seed_of(name))
    target = float(rng.uniform(*CROSS_EXTENT_RANGE))
    tm.apply_scale(target / float(tm.extents.max()))
    cell = float(tm.extents.max()) / 100.0
    while len(tm.faces) > _MAX_CROSS_FACES:  # keep brute-force SDF queries cheap
        tm = _cluster_decimate(tm, cell)
        cell *= 1.3
    try:
        import trimesh

        trimesh.repair.fix_normals(tm)
    except Exception:  # noqa: BLE001 - orientation repair is best effort (needs networkx)
        pass
    raw = _to_object_mesh(tm.vertices, tm.faces, name, path)
    mesh, _ = raw.canonicalised()
    # As it rests: a random_urdfs shape often cannot stand as its file has it (it would topple in MuJoCo
    # before anyone touches it), so its canonical frame is its stable pose, as finishing would rest it.
    from genhoi_core.geometry.rest_pose import rest_geometry

    tilt = rest_geometry(mesh).tilt
    if not np.allclose(tilt, np.eye(3)):
        upright = np.asarray(mesh.vertices) @ tilt.T
        upright *= target / float(np.ptp(upright, axis=0).max())  # the turned bounding box is another size
        mesh, _ = _to_object_mesh(upright, mesh.faces, name, path).canonicalised()
    large = target > _CROSS_LARGE_EXTENT
    spec = GraspSpec("side", (0.3, 0.85), None if large else "top")
    inter = INTERACTIONS_LARGE if large else INTERACTIONS_SMALL
    if mesh.extent[2] < _MIN_PUSH_HEIGHT:
        inter = tuple(i for i in inter if i not in ("push", "pull"))
    return LibraryObject(name=name, category="pybullet", split="cross_dataset", uri=path, mesh=mesh,
                         nouns=nouns, mass="large" if large else "small", grasp=spec, base_interactions=inter)


_MAX_CROSS_FACES = 1500


def _cluster_decimate(tm, cell: float):
    """Vertex-clustering simplification: snap vertices to a ``cell``-metre grid and merge."""
    import trimesh

    v = np.asarray(tm.vertices)
    key = np.round((v - v.min(0)) / cell).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    # cluster representative: the mean of its vertices
    sums = np.zeros((len(first), 3))
    np.add.at(sums, inverse, v)
    counts = np.bincount(inverse, minlength=len(first))[:, None]
    faces = inverse[np.asarray(tm.faces)]
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    out = trimesh.Trimesh(vertices=sums / counts, faces=faces[keep], process=True)
    return out


# --- splits & sampling -------------------------------------------------------------------------

def split_object_names(split: str) -> tuple[str, ...]:
    """Every object name of a split."""
    if split == "seen":
        cats = SEEN_CATEGORIES
    elif split == "unseen":
        cats = UNSEEN_CATEGORIES
    elif split == "cross_dataset":
        return cross_dataset_names()
    else:
        raise GenHOIError(f"unknown split {split!r}; valid splits are {', '.join(SPLITS)}")
    return tuple(f"{c}_{i:02d}" for c in cats for i in range(INSTANCES_PER_CATEGORY))


def split_categories(split: str) -> tuple[str, ...]:
    if split == "seen":
        return SEEN_CATEGORIES
    if split == "unseen":
        return UNSEEN_CATEGORIES
    if split == "cross_dataset":
        return ("pybullet",)
    raise GenHOIError(f"unknown split {split!r}; valid splits are {', '.join(SPLITS)}")


def get_object(name: str) -> LibraryObject:
    """Any object by name (``box_03``, ``pb_duck``, ``pb_random_042``)."""
    if name.startswith("pb_"):
        return cross_dataset_object(name)
    m = re.fullmatch(r"([a-z]+)_(\d{2})", name)
    if not m:
        raise GenHOIError(f"unknown object name {name!r}")
    return procedural_object(m.group(1), int(m.group(2)))


_RANDOM_DRAWS = 200  # names drawn at random for a type before the whole split is searched


def sample_object_name(split: str, rng) -> str:
    """One object name drawn from a split (procedural: category uniformly, then an instance;
    cross-dataset: a named pybullet object half of the time, else random_urdfs 000-499)."""
    if split == "cross_dataset":
        if rng.random() < 0.5:
            return list(CROSS_DATASET_NAMED)[int(rng.integers(len(CROSS_DATASET_NAMED)))]
        return f"pb_random_{int(rng.integers(RANDOM_URDF_COUNT)):03d}"
    cats = split_categories(split)
    return f"{cats[int(rng.integers(len(cats)))]}_{int(rng.integers(INSTANCES_PER_CATEGORY)):02d}"


def sample_object(split: str, rng, *, interaction: str | None = None) -> LibraryObject:
    """A deterministic draw (for a given rng state or int seed) from a split.

    With ``interaction``, names are redrawn until the object supports it.
    """
    if isinstance(rng, (int, np.integer)):
        rng = np.random.default_rng(int(rng))
    if split not in SPLITS:
        raise GenHOIError(f"unknown split {split!r}; valid splits are {', '.join(SPLITS)}")
    for _ in range(_RANDOM_DRAWS):
        try:
            obj = get_object(sample_object_name(split, rng))
        except UnusableObjectError:  # a pybullet_data file without a usable mesh: draw again
            continue
        if interaction is None or interaction in obj.interactions:
            return obj
    # Few objects take this type (a one-hand drag needs a large cross-dataset object that rests 0.5 m
    # tall): look through the whole split, in an order drawn from the same rng.
    names = split_object_names(split)
    for index in rng.permutation(len(names)):
        try:
            obj = get_object(names[int(index)])
        except UnusableObjectError:
            continue
        if interaction in obj.interactions:
            return obj
    raise GenHOIError(f"no object in split {split!r} supports interaction {interaction!r}")
