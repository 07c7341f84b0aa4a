"""Stage 3: an object tipped over one of its bottom edges (the ``tip_over`` type).

The finishing stage otherwise keeps an object in its rest pose turned about the vertical;
a text that tips it over asks for a turn about a bottom edge instead. The edge is the one
of the object's footprint (the convex hull of its lowest vertices) that faces away from
the person, so the top goes away from them; it stays on the floor throughout. The hands
turn the object until its centre of mass is ``RELEASE_PAST_BALANCE`` past that edge (or
until it lands on its next face, if that comes first) and let go; gravity takes it the
rest of the way, which the finishing stage leaves to MuJoCo (its own fall, a rigid body
turning about the edge, only tells the free hands where to keep out of). So the hands follow it only
as far as a person's do: past balance, not down to the floor (a 0.4 x 0.6 m box's side
grasp at 0.42 m moves 0.27 m to the balance point, 0.42 m to 20 degrees past it, 0.62 m to
the floor).

Lengths in metres, angles in radians, times in frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from genhoi_core.data import motion as M
from genhoi_core.data.interactions import min_jerk

_FOOTPRINT_BAND = 0.01  # m; vertices this close above the lowest one form the footprint the object stands on
LEAD_FRAMES = 3  # frames the hands hold the object before it starts to turn (the generator's 3)
TAIL_FRAMES = 2  # frames the phase's hands may still hold it after the turn (the generator's 2)
QUARTER_TURN_FRAMES = 48  # frames; the hands turn an object a quarter turn in this long (the generator: 36-48)
MIN_TIP_FRAMES = 16  # frames; a held phase with fewer frames to turn in does not tip the object
_MAX_LANDING_ANGLE = 0.75 * np.pi  # rad; a shape that lands later than this is turned this far
# rad; the hands let go once the centre of mass is this far over the edge (12 degrees: MuJoCo's welded object,
# lagging the hands, was let go short of balance now and then and fell back; docs/evaluation.md "Tipping over")
RELEASE_PAST_BALANCE = np.radians(20.0)
_GRAVITY = 9.81  # m/s^2
_FALL_SUBSTEPS = 8  # integration steps per frame of the fall


@dataclass(frozen=True)
class PivotEdge:
    """The bottom edge an object turns about: a point on it at floor level, its outward
    horizontal normal (the way the top goes) and its direction (the turn's axis)."""

    point: np.ndarray  # (3,) m, world
    normal: np.ndarray  # (3,) unit, horizontal
    axis: np.ndarray  # (3,) unit, horizontal: z x normal, so a positive turn takes the top along normal


@dataclass(frozen=True)
class TipPlan:
    """How an object tips: about ``edge``, the hands turning it ``release`` rad before they let go,
    landing on its next face at ``landing`` rad."""

    edge: PivotEdge
    release: float  # rad
    landing: float  # rad


def pivot_edge(vertices: np.ndarray, toward: np.ndarray) -> PivotEdge:
    """The footprint edge of ``vertices`` ((N, 3) world, m) whose outward normal is nearest the
    horizontal direction ``toward``: the edge a push along ``toward`` tips the object over."""
    from scipy.spatial import ConvexHull, QhullError

    toward = M.normalize(np.r_[np.asarray(toward, np.float64)[:2], 0.0])
    low = float(vertices[:, 2].min())
    foot = vertices[vertices[:, 2] <= low + _FOOTPRINT_BAND, :2]
    try:
        hull = ConvexHull(foot)
    except (ValueError, QhullError):  # it stands on a point or a line: the edge through its lowest point
        point = foot[np.argmax(foot @ toward[:2])]
        return PivotEdge(point=np.r_[point, low], normal=toward, axis=np.cross([0.0, 0.0, 1.0], toward))
    normals, offsets = hull.equations[:, :2], hull.equations[:, 2]  # outward unit normals: n . x + c <= 0 inside
    best = int(np.argmax(normals @ toward[:2]))
    centre = vertices[:, :2].mean(axis=0)
    point = centre - (normals[best] @ centre + offsets[best]) * normals[best]  # the edge's point nearest the centre
    normal = np.r_[normals[best], 0.0]
    return PivotEdge(point=np.r_[point, low], normal=normal, axis=np.cross([0.0, 0.0, 1.0], normal))


def landing_angle(vertices: np.ndarray, edge: PivotEdge) -> float:
    """The turn (rad) about ``edge`` at which another vertex of ``vertices`` (world, m) reaches the
    floor: the object then lies on its next face."""
    rel = vertices - edge.point
    u, w = rel @ edge.normal, rel[:, 2]  # beyond the edge, above the floor
    raised = w > _FOOTPRINT_BAND
    if not raised.any():
        return 0.0
    return float(min(np.arctan2(w[raised], u[raised]).min(), _MAX_LANDING_ANGLE))


def balance_angle(com: np.ndarray, edge: PivotEdge) -> float:
    """The turn (rad) about ``edge`` that brings the centre of mass ``com`` (world, m) above it."""
    rel = np.asarray(com, np.float64) - edge.point
    return float(np.arctan2(-(rel @ edge.normal), rel[2]))


def tip_plan(vertices: np.ndarray, com: np.ndarray, toward: np.ndarray) -> TipPlan:
    """The :class:`TipPlan` of an object with ``vertices`` and centre of mass ``com`` (world, m) pushed
    over along the horizontal direction ``toward``."""
    edge = pivot_edge(vertices, toward)
    landing = landing_angle(vertices, edge)
    release = min(landing, max(0.0, balance_angle(com, edge)) + RELEASE_PAST_BALANCE)
    return TipPlan(edge=edge, release=release, landing=landing)


def tip_frames(start: int, stop: int, release: float) -> tuple[int, int] | None:
    """Frames [t0, t1] over which a phase held in ``[start, stop)`` turns the object ``release`` rad
    (at the hands' pace, ``QUARTER_TURN_FRAMES``), or None when it holds it too briefly."""
    t0 = start + LEAD_FRAMES
    duration = max(MIN_TIP_FRAMES, int(round(QUARTER_TURN_FRAMES * release / (np.pi / 2))))
    t1 = min(stop - 1 - TAIL_FRAMES, t0 + duration)
    return (t0, t1) if t1 - t0 >= MIN_TIP_FRAMES else None


def turned(position: np.ndarray, rotation: np.ndarray, edge: PivotEdge, angles: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray]:
    """(positions (n, 3), rotations (n, 3, 3)) of an object at ``position``/``rotation`` turned by each
    of ``angles`` (rad, (n,)) about ``edge``."""
    angles = np.asarray(angles, np.float64)
    turn = M._axis_angle(np.broadcast_to(edge.axis, angles.shape + (3,)), angles)
    return edge.point + np.einsum("tij,j->ti", turn, position - edge.point), np.einsum("tij,jk->tik", turn, rotation)


def held_turn(frames: int, release: float) -> np.ndarray:
    """(frames,) rad: the hands' turn, min-jerk from 0 to ``release`` (at rest when they let go)."""
    return release * min_jerk(np.linspace(0.0, 1.0, frames))


def falling_turn(frames: int, plan: TipPlan, com: np.ndarray, gyration_sq: float, fps: float) -> np.ndarray:
    """(frames,) rad after the hands let go: the object falls from rest at ``plan.release`` about its edge as
    a rigid body under gravity (centre of mass ``com``, world m, at the turn's start; ``gyration_sq`` m^2 its
    radius of gyration squared about the edge's direction through the centre of mass) until it lands,
    then lies there. MuJoCo's fall replaces it; this one puts the object where the hands must keep out of."""
    rel = np.asarray(com, np.float64) - plan.edge.point
    u, w = rel @ plan.edge.normal, rel[2]  # centre of mass beyond the edge, above the floor, before the turn
    inertia = gyration_sq + u * u + w * w  # per kg, about the edge (parallel axes)
    theta, omega, dt = plan.release, 0.0, 1.0 / (fps * _FALL_SUBSTEPS)
    out = np.empty(frames)
    for t in range(frames):
        for _ in range(_FALL_SUBSTEPS):
            omega += _GRAVITY * (u * np.cos(theta) + w * np.sin(theta)) / inertia * dt
            theta = min(theta + omega * dt, plan.landing)
        out[t] = theta
    return out
