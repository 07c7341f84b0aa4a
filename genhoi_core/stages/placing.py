"""Stage 3: an object put up on a raised support (the ``place_at_height`` type: "put it on the shelf").

The finishing stage sets the last lifted phase of such a text down on a box it adds to the
scene (:class:`~genhoi_core.geometry.support.SupportBox`) under the object where the hands
let go. This module holds the geometry of that placement that does not depend on the body:
the height a user may ask for, the object's path over the phase, and how far from where it
stood it must be set down for the box to miss its starting footprint.

Lengths in metres, times in frames.
"""

from __future__ import annotations

import numpy as np

from genhoi_core.data import motion as M
from genhoi_core.errors import GenHOIError

DEFAULT_SUPPORT_HEIGHT_M = 0.4  # m; top of the support a "put it on the shelf" text sets the object on
SUPPORT_HEIGHT_RANGE_M = (0.2, 1.0)  # m; the support heights accepted (the arms reach them from standing)
SUPPORT_MARGIN = 0.03  # m; the support reaches this far past the placed object's footprint
LET_GO_FRAMES = 10  # frames; a placement ends at least this long before the sequence does
CLEARANCE = 0.05  # m; the carried object's lowest point stays this far over the support's top until set down


class PlacingError(GenHOIError):
    """A support height outside SUPPORT_HEIGHT_RANGE_M."""


def check_support_height(height_m) -> float:
    """``height_m`` as a float if it is a support height in SUPPORT_HEIGHT_RANGE_M (m), else PlacingError."""
    low, high = SUPPORT_HEIGHT_RANGE_M
    if isinstance(height_m, bool) or not isinstance(height_m, (int, float, np.floating)) \
            or not low <= height_m <= high:  # NaN fails the comparison too
        raise PlacingError(f"support_height_m must be in [{low:g}, {high:g}] m, got {height_m!r}")
    return float(height_m)


def path_height(z: np.ndarray, upright_z: float, support_top: float, up: np.ndarray, down: np.ndarray) -> np.ndarray:
    """(n,) the height (m) of the object's origin over a phase that sets it on a support ``support_top`` high.

    Its own path ``z`` ending on the top (the correction spread over the phase, as a put-down on the
    floor is), never below CLEARANCE over the top once lifted (it comes in above the box, and down onto
    it only over the last frames), never below its resting height on the floor (``upright_z``). ``up``
    (n,) in [0, 1] ramps in after the pick-up and stays at 1; ``down`` ramps in and back out before the
    set-down (the finishing stage's lift envelopes).
    """
    n = len(z)
    on_top = upright_z + support_top
    z = z + (on_top - z[-1]) * M.smoothstep(np.linspace(0.0, 1.0, n))
    return np.maximum(z, upright_z + support_top * up + CLEARANCE * down)


def footprint_half_extents(vertices_world: np.ndarray) -> np.ndarray:
    """(2,) half the width of the axis-aligned box around points' horizontal positions (m)."""
    xy = vertices_world[:, :2]
    return (xy.max(axis=0) - xy.min(axis=0)) / 2.0


def clearing_move(path_xy: np.ndarray, start_half: np.ndarray, support_reach: float, heading: float) -> float:
    """How far (m) a phase must set the object down from where it took it for the support box under it
    (within ``support_reach`` of the object's origin on each axis) to miss the box around its starting
    footprint (``start_half``), moving along its own displacement (ahead of the body, ``heading``, where
    it has none): the first axis along which the two boxes part, CLEARANCE apart."""
    shift = path_xy[-1] - path_xy[0]
    moved = float(np.linalg.norm(shift))
    direction = shift / moved if moved > 1e-3 else np.array([np.cos(heading), np.sin(heading)])
    needed = (start_half + support_reach + CLEARANCE) / np.maximum(np.abs(direction), 1e-6)
    return float(needed.min())
