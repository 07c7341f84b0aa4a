"""A raised support surface in the scene: a static axis-aligned box standing on the floor.

A sequence that puts its object up on a shelf, a ledge or a table (``place_at_height``) carries
its support as ``metadata["support"]``: ``{"center": [x, y, z], "half_extents": [hx, hy, hz]}``
in the world frame, metres, the box's bottom on the floor (z = 0). The data generator writes it,
the finishing stage writes it for a generated placement, and the MuJoCo check, the renderers and
the MCAP / ROS markers read it through :meth:`SupportBox.of`, the one place that parses it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from genhoi_core.errors import SequenceError

METADATA_KEY = "support"
MIN_HEIGHT_M = 0.05  # m; a lower box is a mat, and the floor rule covers it
MAX_HEIGHT_M = 2.0  # m; above a tall shelf nobody places an object in a 4 s clip
MAX_HALF_EXTENT_M = 2.0  # m; half the width of a large table
_FLOOR_TOLERANCE_M = 1e-3  # m; the box's bottom is on the floor within this


@dataclass(frozen=True)
class SupportBox:
    """An axis-aligned box on the floor: ``center`` (3,) and ``half_extents`` (3,), metres."""

    center: np.ndarray
    half_extents: np.ndarray

    def __post_init__(self):
        center = np.asarray(self.center, np.float64).reshape(-1)
        half = np.asarray(self.half_extents, np.float64).reshape(-1)
        if center.shape != (3,) or half.shape != (3,):
            raise SequenceError(f"a support needs a 3-vector center and half_extents, got shapes "
                                f"{center.shape} and {half.shape}")
        if not (np.isfinite(center).all() and np.isfinite(half).all()):
            raise SequenceError("the support's center and half_extents must be finite")
        if (half <= 0.0).any() or (half[:2] > MAX_HALF_EXTENT_M).any():
            raise SequenceError(f"the support's half extents must be in (0, {MAX_HALF_EXTENT_M:g}] m, got {half}")
        if abs(center[2] - half[2]) > _FLOOR_TOLERANCE_M:
            raise SequenceError(f"the support must stand on the floor (bottom at z = 0), its bottom is at "
                                f"{center[2] - half[2]:.3f} m")
        if not MIN_HEIGHT_M <= 2 * half[2] <= MAX_HEIGHT_M:
            raise SequenceError(f"the support's height must be in [{MIN_HEIGHT_M:g}, {MAX_HEIGHT_M:g}] m, "
                                f"got {2 * half[2]:.3f}")
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "half_extents", half)

    # -- construction -------------------------------------------------------

    @classmethod
    def of(cls, sequence_or_metadata) -> "SupportBox | None":
        """The support of a sequence (or of its metadata dict); None when it has none."""
        meta = getattr(sequence_or_metadata, "metadata", sequence_or_metadata)
        entry = meta.get(METADATA_KEY) if isinstance(meta, dict) else None
        if entry is None:
            return None
        if not isinstance(entry, dict) or not {"center", "half_extents"} <= set(entry):
            raise SequenceError(f"metadata[{METADATA_KEY!r}] must hold 'center' and 'half_extents'")
        return cls(entry["center"], entry["half_extents"])

    @classmethod
    def under(cls, footprint_xy: np.ndarray, top_m: float, margin_m: float) -> "SupportBox":
        """The box from the floor up to ``top_m`` under points ``footprint_xy`` (N, 2), ``margin_m`` wider."""
        xy = np.asarray(footprint_xy, np.float64).reshape(-1, 2)
        lo, hi = xy.min(axis=0) - margin_m, xy.max(axis=0) + margin_m
        return cls(np.array([*(lo + hi) / 2, top_m / 2]), np.array([*(hi - lo) / 2, top_m / 2]))

    def to_metadata(self) -> dict:
        """The JSON form stored in ``metadata["support"]``."""
        return {"center": [float(x) for x in self.center], "half_extents": [float(x) for x in self.half_extents]}

    # -- accessors ------------------------------------------------------------

    @property
    def top_m(self) -> float:
        """Height of the top surface above the floor (m)."""
        return float(self.center[2] + self.half_extents[2])

    def signed_distance(self, points) -> np.ndarray:
        """Signed distance (m, negative inside) of world points (..., 3) to the box."""
        q = np.abs(np.asarray(points, np.float64) - self.center) - self.half_extents
        return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)

    def outward_normal(self, points) -> np.ndarray:
        """(..., 3) unit gradient of :meth:`signed_distance` at world points (..., 3): the way out of the box
        from inside (through the nearest face), straight away from it outside."""
        offset = np.asarray(points, np.float64) - self.center
        q = np.abs(offset) - self.half_extents
        side = np.where(offset < 0.0, -1.0, 1.0)
        outside = np.maximum(q, 0.0) * side
        length = np.linalg.norm(outside, axis=-1, keepdims=True)
        nearest = np.eye(3)[np.argmax(q, axis=-1)] * side
        return np.where(length > 1e-12, outside / np.maximum(length, 1e-12), nearest)

    def over_top(self, points_xy) -> np.ndarray:
        """(...,) bool: world points (..., 2) above the top face's footprint."""
        return np.all(np.abs(np.asarray(points_xy, np.float64)[..., :2] - self.center[:2]) <= self.half_extents[:2],
                      axis=-1)

    def height_above_top(self, points) -> np.ndarray:
        """(...,) height (m) of world points (..., 3) over the top face; +inf off its footprint."""
        points = np.asarray(points, np.float64)
        return np.where(self.over_top(points[..., :2]), points[..., 2] - self.top_m, np.inf)
