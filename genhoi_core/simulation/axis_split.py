"""A fast, coarse convex decomposition: split the mesh by axis-aligned planes into hulls.

The fallback of :func:`genhoi_core.simulation.model.convex_decomposition` when
CoACD does not finish within its time budget, and fast enough (0.1-1 s) to run
on the request's critical path. The mesh is represented by points: on its
surface (area-weighted samples plus its vertices, deterministic) and, for a
closed mesh, on a grid inside it (generalised winding number), so that pieces
are solid chunks rather than shells. Starting from
one piece holding every point, the piece whose convex hull bulges farthest past
the solid (its *concavity*: the largest distance from a point on the hull's
surface to the nearest point of the mesh, the measure CoACD bounds) is cut
in two by the axis-aligned plane, among a few candidates per axis, that leaves
the smallest total hull volume. That repeats until every piece's concavity is
under ``threshold`` x the mesh's bounding-box diagonal or there are ``max_hulls``
pieces. Each side of a cut also gets its points near the cut projected onto the
cut plane, so neighbouring pieces meet at the plane instead of leaving a gap of
one point spacing (and neither reaches across it). A piece whose points are
flat (a sheet of an open mesh) is thickened to ``MIN_THICKNESS_M`` so that it
stays a solid collision hull.
"""

from __future__ import annotations

import numpy as np

SURFACE_SAMPLES = 2000  # points on the mesh surface that stand for it
INTERIOR_GRID = 24  # interior grid points along the bounding box's longest side (closed meshes)
HULL_PROBES = 400  # points on a piece's hull surface where its concavity is measured
CUT_FRACTIONS = (0.2, 0.35, 0.5, 0.65, 0.8)  # candidate cut positions along each axis of a piece
MAX_VERTEX_CUTS = 8  # a piece spanning at most this many distinct vertex coordinates is also cut at them
_VERTEX_CUT_ROUND_M = 1e-3  # vertex coordinates closer than this count as one (boxy meshes: exact cuts)
MIN_THICKNESS_M = 0.005  # flat pieces (sheets of open meshes) become slabs this thick
_MIN_PIECE_POINTS = 8  # smaller pieces are merged away (no split leaves one)
EVAL_POINTS = 600  # points a candidate cut is scored on (the chosen cut uses all)
_TIE_PENALTY = 0.05  # relative hull volume by which a cut along the shortest axis must win (sampling noise is ~1-3 %)
_SEED = 0  # surface sampling is deterministic: same mesh, same hulls


def surface_points(vertices: np.ndarray, faces: np.ndarray, count: int = SURFACE_SAMPLES) -> np.ndarray:
    """(count + V, 3) area-weighted random points on the triangles plus the vertices."""
    tri = vertices[faces]  # (F, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if not area.sum() > 0:
        return vertices.copy()
    rng = np.random.default_rng(_SEED)
    pick = rng.choice(len(faces), size=count, p=area / area.sum())
    u, v = rng.random((2, count))
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    t = tri[pick]
    points = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    return np.concatenate([points, vertices])


def interior_points(vertices: np.ndarray, faces: np.ndarray, cells: int = INTERIOR_GRID) -> np.ndarray:
    """Points of a regular grid (``cells`` along the longest side) inside the closed mesh.

    Inside means a positive winding number, counted along vertical rays: every
    triangle a grid column crosses above a point adds the sign of its normal's z
    (+1 leaving the solid, -1 entering). Unlike crossing parity this stays right
    where closed parts overlap (objects built as a union of boxes count 2 there).
    """
    lo, hi = vertices.min(0), vertices.max(0)
    step = float((hi - lo).max()) / cells
    # Off the half-step grid by an irrational fraction, so columns do not run exactly
    # through the edges of meshes with round coordinates (which would count twice).
    xs, ys, zs = (np.arange(a + (0.5 + 1e-3 * np.sqrt(2.0) * (k + 1)) * step, b, step)
                  for k, (a, b) in enumerate(zip(lo, hi)))
    gx, gy = (g.ravel() for g in np.meshgrid(xs, ys, indexing="ij"))  # (C,) column positions
    tri = vertices[faces]  # (F, 3, 3)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    normal_z = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    keep = np.abs(normal_z) > 1e-15  # vertical triangles are never crossed by a vertical ray
    a, b, c, normal_z = a[keep], b[keep], c[keep], normal_z[keep]
    # Barycentric coordinates of every column in every triangle's xy projection: (C, F).
    px, py = gx[:, None] - a[None, :, 0], gy[:, None] - a[None, :, 1]
    u = (px * (c[:, 1] - a[:, 1]) - py * (c[:, 0] - a[:, 0])) / normal_z
    v = (py * (b[:, 0] - a[:, 0]) - px * (b[:, 1] - a[:, 1])) / normal_z
    col, face = np.nonzero((u >= 0) & (v >= 0) & (u + v <= 1))
    z_hit = a[face, 2] + u[col, face] * (b[face, 2] - a[face, 2]) + v[col, face] * (c[face, 2] - a[face, 2])
    winding = np.zeros((len(gx), len(zs)))
    np.add.at(winding, col, (zs[None, :] < z_hit[:, None]) * np.sign(normal_z[face])[:, None])
    inside = winding > 0.5
    c_idx, z_idx = np.nonzero(inside)
    return np.stack([gx[c_idx], gy[c_idx], zs[z_idx]], axis=1)


def _solid(points: np.ndarray) -> np.ndarray:
    """``points``, thickened along their thinnest direction when they are (nearly) flat."""
    centred = points - points.mean(0)
    _, sing, vt = np.linalg.svd(centred, full_matrices=False)
    thickness = np.ptp(centred @ vt[2])
    if thickness >= MIN_THICKNESS_M:
        return points
    shift = 0.5 * (MIN_THICKNESS_M - thickness) * vt[2]
    return np.concatenate([points + shift, points - shift])


class _Piece:
    """A subset of the surface points, its hull and its concavity."""

    def __init__(self, points: np.ndarray, tree, rng):
        from scipy.spatial import ConvexHull

        self.points = points
        self.hull = ConvexHull(_solid(points))
        self.volume = float(self.hull.volume)
        self._tree, self._rng = tree, rng
        self._concavity = None

    @property
    def concavity(self) -> float:
        if self._concavity is None:
            hull_pts = self.hull.points
            tri = hull_pts[self.hull.simplices]  # (S, 3, 3)
            area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
            pick = self._rng.choice(len(tri), size=HULL_PROBES, p=area / area.sum())
            u, v = self._rng.random((2, HULL_PROBES))
            flip = u + v > 1.0
            u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
            t = tri[pick]
            probes = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
            self._concavity = float(self._tree.query(probes)[0].max())
        return self._concavity


def _cuts(lo: float, hi: float, coords: np.ndarray) -> list[float]:
    """Candidate cut positions in (lo, hi): fixed fractions, plus the mesh's own vertex coordinates
    when there are few of them (the faces of box-built objects: chairs, tables, steps)."""
    cuts = [lo + f * (hi - lo) for f in CUT_FRACTIONS]
    inner = np.unique(np.round(coords[(coords > lo + _VERTEX_CUT_ROUND_M) & (coords < hi - _VERTEX_CUT_ROUND_M)]
                               / _VERTEX_CUT_ROUND_M)) * _VERTEX_CUT_ROUND_M
    if len(inner) > MAX_VERTEX_CUTS:
        return cuts
    # Just off the face on either side: a cut exactly in a face plane would be ambiguous.
    return cuts + [c + side * 0.5 * _VERTEX_CUT_ROUND_M for c in inner for side in (-1.0, 1.0)]


def _sides(points: np.ndarray, axis: int, cut: float, band: float) -> tuple[np.ndarray, np.ndarray]:
    """The points below / above the plane, each with its own points within ``band`` of it
    projected onto the plane (the cross-section, so the two pieces meet there)."""
    coord = points[:, axis]
    below = coord < cut
    out = []
    for side, near in ((below, coord >= cut - band), (~below, coord <= cut + band)):
        flat = points[side & near].copy()
        flat[:, axis] = cut
        out.append(np.concatenate([points[side], flat]))
    return out[0], out[1]


def _hull_volume(points: np.ndarray) -> float:
    from scipy.spatial import ConvexHull

    return float(ConvexHull(_solid(points)).volume)


def _best_split(piece: _Piece, band: float, vertices: np.ndarray, tree, rng) -> tuple[_Piece, _Piece] | None:
    """The two pieces of the axis-aligned cut with the smallest total hull volume, if any cut works.

    Candidates are scored on a random subset of the piece's points (EVAL_POINTS);
    the chosen cut is then made with all of them.
    """
    from scipy.spatial import QhullError

    points = piece.points
    sample = points[rng.choice(len(points), EVAL_POINTS, replace=False)] if len(points) > EVAL_POINTS else points
    lo, hi = points.min(0), points.max(0)
    extent = np.maximum(hi - lo, 1e-12)
    scored = []
    for axis in range(3):
        for cut in _cuts(lo[axis], hi[axis], vertices[:, axis]):
            below, above = _sides(sample, axis, cut, band)
            if min(len(below), len(above)) < _MIN_PIECE_POINTS:
                continue
            try:
                volume = _hull_volume(below) + _hull_volume(above)
            except (QhullError, ValueError):
                continue
            # Ties (a ring: cut across or through the middle, the hull volume stays the same)
            # go to the piece's longer axis, the one the next cut can make progress on.
            scored.append((volume * (1.0 + _TIE_PENALTY * (1.0 - extent[axis] / extent.max())), axis, cut))
    for _, axis, cut in sorted(scored):
        below, above = _sides(points, axis, cut, band)
        if min(len(below), len(above)) >= _MIN_PIECE_POINTS:
            try:
                return _Piece(below, tree, rng), _Piece(above, tree, rng)
            except (QhullError, ValueError):
                continue
    return None


def axis_split_hulls(vertices: np.ndarray, faces: np.ndarray, *, max_hulls: int, threshold: float,
                     closed: bool) -> list[np.ndarray]:
    """Vertex arrays of at most ``max_hulls`` convex pieces covering the mesh (see module doc);
    ``closed``: the mesh is watertight, so its inside is filled with grid points too."""
    from scipy.spatial import cKDTree

    vertices, faces = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    points = surface_points(vertices, faces)
    if closed:
        points = np.concatenate([points, interior_points(vertices, faces)])
    tree = cKDTree(points)
    rng = np.random.default_rng(_SEED)
    diagonal = float(np.linalg.norm(np.ptp(points, axis=0)))
    # Points near a cut that are projected onto it: at least one neighbour spacing (and one
    # interior grid step, for closed meshes) deep, so the cross-section is complete.
    band = float(np.median(tree.query(points, k=2)[0][:, 1]))
    if closed:
        band = max(band, float(np.ptp(vertices, axis=0).max()) / INTERIOR_GRID)
    pieces = [_Piece(points, tree, rng)]
    done: list[_Piece] = []  # pieces no cut improves
    while pieces and len(pieces) + len(done) < max_hulls:
        worst = max(range(len(pieces)), key=lambda i: pieces[i].concavity)
        if pieces[worst].concavity <= threshold * diagonal:
            break
        split = _best_split(pieces[worst], band, vertices, tree, rng)
        if split is None:
            done.append(pieces.pop(worst))
            continue
        pieces[worst:worst + 1] = list(split)
    return [p.hull.points[p.hull.vertices] for p in pieces + done]
