"""Stage 3: an object put up on a raised support (the ``place_at_height`` type: "put it on the shelf").

The finishing stage sets the last lifted phase of such a text down on a box it adds to the
scene (:class:`~genhoi_core.geometry.support.SupportBox`) under the object where the hands
let go. This module holds the geometry of that placement that does not depend on the body:
the height a user may ask for, the object's path over the phase, and how far from where it
stood it must be set down for the box to miss its starting footprint.

Lengths in metres, times in frames.
"""

from __future__ import annotations

import re

import numpy as np

from genhoi_core.data import motion as M
from genhoi_core.errors import GenHOIError
from genhoi_core.text.validation import TextError

DEFAULT_SUPPORT_HEIGHT_M = 0.4  # m; top of the support a "put it on the shelf" text sets the object on
SUPPORT_HEIGHT_RANGE_M = (0.2, 1.0)  # m; the support heights accepted (the arms reach them from standing)
SUPPORT_MARGIN = 0.03  # m; the support reaches this far past the placed object's footprint
LET_GO_FRAMES = 10  # frames; a placement ends at least this long before the sequence does
CLEARANCE = 0.05  # m; the carried object's lowest point stays this far over the support's top until set down


class PlacingError(GenHOIError):
    """A support height outside SUPPORT_HEIGHT_RANGE_M."""


class TextHeightError(PlacingError, TextError):
    """A text that asks for a support height outside SUPPORT_HEIGHT_RANGE_M, or for two heights."""


# A length written in a text, "70 cm", "0.7m", "2 ft", "28-inch": number, then unit.
_LENGTH = (r"(?<![\w.])(\d+(?:\.\d+)?)[\s-]*(mm|millimet(?:er|re)s?|cm|centimet(?:er|re)s?|m|met(?:er|re)s?|"
           r"inch(?:es)?|in|ft|foot|feet)(?![\w])")
_METRES_PER_UNIT = {"mm": 0.001, "mi": 0.001, "cm": 0.01, "ce": 0.01, "m": 1.0, "me": 1.0, "in": 0.0254,
                    "ft": 0.3048, "fo": 0.3048, "fe": 0.3048}  # by the unit's first two letters
_SUPPORT_NOUN = (r"(?:shel(?:f|ves)|ledge|table(?:\s*top)?|counter(?:top)?|worktop|platform|cabinet|cupboard|"
                 r"dresser|sideboard|desk|bench|stand|surface)")
# Only a length that a support or a height word sits right beside is the support's height, so that
# "put the 30 cm box on the shelf" or "the table 1 m ahead" keep the default: "the 70 cm shelf", "a 0.8 m
# high table", "the shelf at 70 cm", "the counter, 90 cm high", "at a height of 0.7 m", "set it 60 cm up".
_HEIGHT_PHRASES = tuple(re.compile(p, re.IGNORECASE) for p in (
    _LENGTH + r"[\s-]*(?:(?:high|tall)[\s-]+)?" + _SUPPORT_NOUN + r"\b",
    r"\b" + _SUPPORT_NOUN + r"\W+(?:(?:that|which)\s+is\s+)?" + _LENGTH + r"[\s-]+(?:high|tall)\b",
    r"\b" + _SUPPORT_NOUN + r"\s+at\s+" + _LENGTH,
    r"\b(?:height|high)\s+of\s+" + _LENGTH,
    _LENGTH + r"\s+(?:up|high|off the (?:floor|ground)|above the (?:floor|ground))\b",
))


def height_in_text(text: str) -> float | None:
    """The support height (m) a text writes out ("put the box on the 70 cm shelf": 0.7), or None.

    Only a length beside a support noun or a height word counts (see _HEIGHT_PHRASES); a text
    that gives two different such heights, or one outside SUPPORT_HEIGHT_RANGE_M, is a
    TextHeightError, not a guess.
    """
    found = []
    for pattern in _HEIGHT_PHRASES:
        for match in pattern.finditer(text):
            metres = float(match.group(1)) * _METRES_PER_UNIT[match.group(2).lower()[:2]]
            found.append((match.start(1), round(metres, 4), match.group(0).strip()))
    heights = sorted({metres for _, metres, _ in found})
    if not heights:
        return None
    if len(heights) > 1:
        said = ", ".join(f'"{phrase}"' for _, _, phrase in sorted(found))
        raise TextHeightError(f"the text gives {len(heights)} support heights ({said}); give one")
    low, high = SUPPORT_HEIGHT_RANGE_M
    if not low <= heights[0] <= high:
        raise TextHeightError(f"the text asks for a support {heights[0]:g} m high ({found[0][2]!r}); "
                              f"heights in [{low:g}, {high:g}] m are supported")
    return heights[0]


def support_height(text: str, asked_m: float | None = None,
                   default_m: float = DEFAULT_SUPPORT_HEIGHT_M) -> float:
    """The height (m) of the support a placing text sets the object on: ``asked_m`` when given
    (an explicit option wins), else the height the text writes out, else ``default_m``."""
    if asked_m is not None:
        return check_support_height(asked_m)
    written = height_in_text(text)
    return check_support_height(default_m if written is None else written)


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
