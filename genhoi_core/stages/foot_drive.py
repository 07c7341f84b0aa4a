"""Stage 3, kicks: the object's path where a known foot drives it along the floor.

A retrieved kick motion knows which foot kicks and when (the motion library's
``foot_contacts``, written from the generator's ``foot_contact_interval``): the
foot comes to the object's near face at frame c0, drives it forward until c1,
and swings back. Two things are lost in stage 2 on such motions, and restored here:

* **The swing.** ContactDM is bound to the motion at its K = 5 keyframes, 30
  frames apart; a 30-frame kick between two of them comes out a fraction of its
  length. :func:`with_kicking_leg` gives the kicking leg the retrieved motion's
  own rotations around the drive (blended in and out).
* **The object's path.** ContactDM's object barely moves (stage 1 places the
  object where it stands, not where a foot will send it), so the finishing stage
  makes the foot's contact consistent, as it does for the hands: the object
  stands where the kicking foot's capsule meets its near face at c0
  (:func:`kicked_path`, which also plans the push: as far as the capsule
  advances into it, a kinematic pusher on a sliding object). MuJoCo then moves
  it under the finished body, which replaces that plan (a ball rolls on;
  ``finishing._moved_by_physics``).

Lengths in metres, frames of the sequence.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from genhoi_core import rotations
from genhoi_core.sequence import HOISequence

CONTACT_GAP = 0.001  # m; the foot capsule's surface stays this far from the object's (touching, not inside)
MIN_DRIVE = 0.02  # m; a kicking foot that advances less than this in its contact frames drives nothing
SURFACE_SAMPLES = 6000  # object surface points the capsule is cleared against (~1 cm apart on a 0.5 m box)
SWING_BEFORE = 16  # frames before c0 in which the kicking leg leaves the gait (the generator: 11-14)
SWING_AFTER = 19  # frames after c1 in which it is back on the floor (the generator: 12-17)
BLEND_FRAMES = 6  # frames over which the leg blends from ContactDM's rotations to the motion's and back
_LEGS = ((1, 4, 7, 10), (2, 5, 8, 11))  # hip, knee, ankle, foot joints of the left and right leg (SMPL)
_SEARCH_M = 1.5  # m; the farthest the object is placed or pushed along the kick in one search
_BISECTIONS = 30  # halvings of the search interval: 1.5 m / 2**30, far below a millimetre


@dataclass(frozen=True)
class FootDrive:
    """The kicking foot (0 left, 1 right) touches the object for frames ``start <= t < stop``."""

    foot: int
    start: int
    stop: int

    @classmethod
    def of(cls, interval, num_frames: int) -> "FootDrive | None":
        """From a ``[foot, c0, c1]`` interval; None when it is absent, malformed or outside the sequence
        (it can come from a given motion's metadata)."""
        try:
            foot, start, stop = (int(x) for x in interval)
        except (TypeError, ValueError, OverflowError):
            return None
        stop = min(stop, num_frames)
        return cls(foot, start, stop) if foot in (0, 1) and 0 <= start < stop - 1 else None


def with_kicking_leg(seq: HOISequence, motion: HOISequence, drive: FootDrive) -> HOISequence:
    """``seq`` with the kicking leg's local rotations taken from ``motion`` (the retrieved kick) from
    SWING_BEFORE frames before the drive to SWING_AFTER after it, blended over BLEND_FRAMES at both
    ends; joints are the FK of the result."""
    T = seq.num_frames
    frames = np.arange(T)
    first, last = drive.start - SWING_BEFORE, drive.stop + SWING_AFTER
    ramp_in = np.clip((frames - first + BLEND_FRAMES) / BLEND_FRAMES, 0.0, 1.0)
    ramp_out = np.clip((last + BLEND_FRAMES - frames) / BLEND_FRAMES, 0.0, 1.0)
    weight = np.minimum(ramp_in, ramp_out)[:, None, None]  # (T, 1, 1), 1 inside [first, last]
    legs = list(_LEGS[drive.foot])
    own = np.asarray(seq.local_rot6d, np.float64)
    theirs = np.asarray(motion.local_rot6d, np.float64)[np.minimum(frames, motion.num_frames - 1)]
    blended = own.copy()
    blended[:, legs] = (1.0 - weight) * own[:, legs] + weight * theirs[:, legs]  # 6D lerp, re-orthonormalised
    return HOISequence.from_local_rotations(
        root_pos=seq.root_pos, local_rot=rotations.rot6d_to_matrix(blended), object_pos=seq.object_pos,
        object_rot=seq.object_rot, contacts=seq.contacts, rest_offsets=seq.rest_offsets, fps=seq.fps,
        text=seq.text, object_mesh=seq.object_mesh, object_mesh_uri=seq.object_mesh_uri,
        object_mesh_sha256=seq.object_mesh_sha256, metadata=dict(seq.metadata))


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., N) distance of (N, 3) points to the segments a-b, a and b (..., 3)."""
    ab = b - a
    ap = points - a[..., None, :]
    u = np.clip(np.einsum("...nk,...k->...n", ap, ab) / np.maximum((ab * ab).sum(-1), 1e-12)[..., None], 0.0, 1.0)
    return np.linalg.norm(ap - u[..., None] * ab[..., None, :], axis=-1)


def _first_clear(clearance, count: int, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Per item, the smallest shift in [low, high] with ``clearance(shift) >= CONTACT_GAP`` (bisection;
    the clearance grows with the shift for an object ahead of the foot)."""
    low, high = np.broadcast_to(low, (count,)).astype(np.float64), np.broadcast_to(high, (count,)).astype(np.float64)
    clear_at_low = clearance(low) >= CONTACT_GAP
    for _ in range(_BISECTIONS):
        mid = 0.5 * (low + high)
        ok = clearance(mid) >= CONTACT_GAP
        high, low = np.where(ok, mid, high), np.where(ok, low, mid)
    return np.where(clear_at_low, low, high)


def push_direction(capsules: np.ndarray, drive: FootDrive) -> np.ndarray | None:
    """(3,) unit horizontal direction the kicking foot advances in during the drive; None when it
    advances less than ``MIN_DRIVE``. ``capsules``: (T, 2, 3) its capsule's axis end points, world."""
    mid = capsules.mean(axis=1)
    travel = mid[drive.stop - 1, :2] - mid[drive.start, :2]
    if np.linalg.norm(travel) < MIN_DRIVE:
        return None
    return np.r_[travel / np.linalg.norm(travel), 0.0]


def kicked_path(capsules: np.ndarray, radius: float, surface: np.ndarray, object_rot: np.ndarray,
                origin_height: float, drive: FootDrive, forward: np.ndarray) -> np.ndarray:
    """The object's (T, 3) positions under a foot drive along ``forward`` (:func:`push_direction`).

    The object stands centred on the line of the push, its near face touching the foot at
    ``drive.start``; it moves only where the foot would otherwise enter it, then rests.

    Args:
        capsules: (T, 2, 3) the kicking foot capsule's axis end points per frame, world.
        radius: that capsule's radius, m.
        surface: (N, 3) points on the object's surface in its own frame.
        object_rot: (3, 3) the object's (constant) world rotation while it slides.
        origin_height: m, the height of the object's origin standing on the floor in that rotation.
        drive: which foot and frames.
        forward: (3,) unit horizontal push direction.
    """
    T = len(capsules)
    s, e = drive.start, drive.stop
    mid = capsules.mean(axis=1)  # (T, 3) capsule centres
    world = surface @ object_rot.T  # (N, 3) the surface about the object's origin, world axes
    base = np.array([mid[s, 0], mid[s, 1], origin_height])  # on the floor below the foot at first contact

    def clearance_of(frames):
        def clearance(shift):  # the object's origin at base + shift * forward
            origin = base + shift[:, None] * forward  # (F, 3)
            points = world[None] + origin[:, None]  # (F, N, 3)
            a, b = capsules[frames, 0], capsules[frames, 1]
            return _segment_distance(points, a, b).min(axis=-1) - radius
        return clearance

    placed = _first_clear(clearance_of(np.array([s])), 1, 0.0, _SEARCH_M)[0]
    drive_frames = np.arange(s, e)
    needed = _first_clear(clearance_of(drive_frames), len(drive_frames), placed, placed + _SEARCH_M)
    shift = np.full(T, placed)
    shift[s:e] = np.maximum.accumulate(needed)  # pushed, never pulled back
    shift[e:] = shift[e - 1]
    return base[None] + shift[:, None] * forward
