"""Motion-synthesis primitives for the procedural HOI generator.

Everything here is vectorised over frames (and over the two limbs of a pair)
with plain numpy: rotation builders, analytic two-bone IK, the hand frame that
puts the palm on a surface, a footstep/gait planner with planted stance feet and
heel-off/toe-off, and :func:`solve_pose`, which turns a body plan (pelvis path,
heading, squat depth, trunk bend, ankle targets, wrist targets) into a root
translation plus 22 *local* joint rotations. Joint positions are never written
directly: the caller runs forward kinematics on the returned rotations
(``HOISequence.from_local_rotations``), so joints and rotations always agree.

World frame (REP-103): x forward, y left, z up, metres. Rest pose = SMPL T-pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from genhoi_core import skeleton as sk

# --- constants ---------------------------------------------------------------

ANKLE_HEIGHT = 0.08  # m; ankle joint above the floor when the foot is flat (skeleton._ANKLE_HEIGHT)
PALM_OFFSET = 0.033  # m; hand joint (and hand-capsule axis) distance from the grasped surface
HAND_PAD = 0.05  # m; the hand capsule runs from the wrist to 5 cm past the hand joint (body.py)
HAND_RADIUS = 0.03  # m; hand capsule radius (body.py)
LEG_REACH = 0.985  # max hip-ankle distance as a fraction of thigh+shin (knees never lock)
ARM_REACH = 0.995  # IK clamps the shoulder-wrist distance here; plans keep <= PLAN_ARM_REACH
PLAN_ARM_REACH = 0.95  # posture planner keeps the wrist within this fraction of the arm length

_L, _R = 0, 1  # limb index in every (…, 2, …) pair: left, right
_HIP = (1, 2)
_KNEE = (4, 5)
_ANKLE = (7, 8)
_TOE = (10, 11)
_COLLAR = (13, 14)
_SHOULDER = (16, 17)
_ELBOW = (18, 19)
_WRIST = (20, 21)
_HAND = (22, 23)
_SPINE = (3, 6, 9)
_PELVIS_BEND_SHARE = 0.6  # fraction of the trunk pitch taken at the hips (pelvis tilt)


# --- small vector/rotation helpers ----------------------------------------------

def normalize(v: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), eps)


def rot_z(angle) -> np.ndarray:
    a = np.asarray(angle, np.float64)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1], out[..., 2, 2] = c, -s, s, c, 1.0
    return out


def rot_y(angle) -> np.ndarray:
    """Rotation about +y; a positive angle tips +x (forward) down, i.e. bends forward."""
    a = np.asarray(angle, np.float64)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    out[..., 0, 0], out[..., 0, 2], out[..., 2, 0], out[..., 2, 2], out[..., 1, 1] = c, s, -s, c, 1.0
    return out


def rot_x(angle) -> np.ndarray:
    a = np.asarray(angle, np.float64)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    out[..., 1, 1], out[..., 1, 2], out[..., 2, 1], out[..., 2, 2], out[..., 0, 0] = c, -s, s, c, 1.0
    return out


def frame(direction: np.ndarray, side: np.ndarray) -> np.ndarray:
    """Orthonormal matrix with columns [d, s_perp, d x s_perp] (side orthogonalised against d)."""
    d = normalize(direction)
    s = side - np.sum(side * d, axis=-1, keepdims=True) * d
    bad = np.linalg.norm(s, axis=-1) < 1e-6
    if np.any(bad):  # side parallel to direction: any perpendicular will do
        helper = np.where(np.abs(d[..., :1]) < 0.9, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
        alt = np.cross(d, helper)
        s = np.where(bad[..., None], alt, s)
    s = normalize(s)
    return np.stack([d, s, np.cross(d, s)], axis=-1)


def align(rest_dir, rest_side, world_dir, world_side) -> np.ndarray:
    """Rotation taking rest_dir -> world_dir and (orthogonalised) rest_side -> world_side."""
    rest = frame(np.broadcast_to(rest_dir, np.shape(world_dir)), np.broadcast_to(rest_side, np.shape(world_dir)))
    return frame(world_dir, world_side) @ np.swapaxes(rest, -1, -2)


def smoothstep(x) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def ramp(t: np.ndarray, start: float, stop: float) -> np.ndarray:
    """Smooth 0 -> 1 between frames start and stop (step at start if stop <= start)."""
    if stop <= start:
        return (t >= start).astype(np.float64)
    return smoothstep((t - start) / (stop - start))


def wrap_angle(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def erode_blur(values: np.ndarray, window: int) -> np.ndarray:
    """Moving minimum then moving average, same window: smooth and never above ``values``."""
    if window <= 1:
        return values.copy()
    half = window // 2
    padded = np.pad(values, half, mode="edge")
    from numpy.lib.stride_tricks import sliding_window_view

    eroded = sliding_window_view(padded, 2 * half + 1).min(axis=-1)
    padded = np.pad(eroded, half, mode="edge")
    return sliding_window_view(padded, 2 * half + 1).mean(axis=-1)


def gaussian_smooth(values: np.ndarray, sigma: float, axis: int = 0) -> np.ndarray:
    if sigma <= 0:
        return values.copy()
    from scipy.ndimage import gaussian_filter1d

    return gaussian_filter1d(values, sigma, axis=axis, mode="nearest")


# --- rest-pose derived quantities ------------------------------------------------

@dataclass(frozen=True)
class Limbs:
    """Bone vectors of one body shape that the IK needs."""

    offsets: np.ndarray  # (24, 3)
    thigh: np.ndarray  # (2,) lengths
    shin: np.ndarray
    upper_arm: np.ndarray
    forearm: np.ndarray
    standing_height: float  # pelvis z standing straight (m)
    foot_xy: np.ndarray  # (2, 2) neutral ankle xy relative to the pelvis, body frame
    hand_axis: np.ndarray  # (2, 3) rest direction of the hand capsule axis (wrist -> hand + pad)
    palm: np.ndarray  # (2, 3) rest palm normal (points out of the palm)

    @classmethod
    def from_offsets(cls, offsets: np.ndarray) -> "Limbs":
        offsets = np.asarray(offsets, np.float64)
        n = lambda j: float(np.linalg.norm(offsets[j]))  # noqa: E731
        rest = sk.rest_joints(offsets)
        axes, palms = [], []
        for side, sign in ((0, 1.0), (1, -1.0)):
            off = offsets[_HAND[side]]
            axis = normalize(off + np.array([0.0, sign * HAND_PAD, 0.0]))
            perp = off - np.dot(off, axis) * axis
            palm = normalize(np.cross(axis, perp)) if np.linalg.norm(perp) > 1e-6 else np.array([0, 0, -1.0])
            palm = palm - np.dot(palm, axis) * axis
            palm = normalize(palm)
            if palm[2] > 0:
                palm = -palm
            axes.append(axis)
            palms.append(palm)
        return cls(offsets=offsets,
                   thigh=np.array([n(4), n(5)]), shin=np.array([n(7), n(8)]),
                   upper_arm=np.array([n(18), n(19)]), forearm=np.array([n(20), n(21)]),
                   standing_height=sk.standing_root_height(offsets),
                   foot_xy=rest[list(_ANKLE), :2].copy(),
                   hand_axis=np.array(axes), palm=np.array(palms))

    @property
    def leg_length(self) -> np.ndarray:
        return self.thigh + self.shin

    @property
    def arm_length(self) -> np.ndarray:
        return self.upper_arm + self.forearm


# --- analytic IK -------------------------------------------------------------------

def two_bone_ik(root, target, l1, l2, pole, max_reach: float):
    """Analytic two-bone IK, batched.

    Returns (mid, end, hinge, reached): the middle-joint and end positions (end
    clamped onto the reachable shell), the hinge axis (rotation about it flexes
    the joint) and whether the target was reachable without clamping.
    """
    l1 = np.asarray(l1, np.float64)[..., None]
    l2 = np.asarray(l2, np.float64)[..., None]
    v = target - root
    dist = np.linalg.norm(v, axis=-1, keepdims=True)
    d = v / np.maximum(dist, 1e-9)
    lo = np.abs(l1 - l2) + 0.02 * (l1 + l2)
    hi = max_reach * (l1 + l2)
    reach = np.clip(dist, lo, hi)
    reached = ((dist >= lo - 1e-9) & (dist <= hi + 1e-9))[..., 0]
    cos_a = np.clip((l1 ** 2 + reach ** 2 - l2 ** 2) / (2 * l1 * reach), -1.0, 1.0)
    sin_a = np.sqrt(1.0 - cos_a ** 2)
    p = pole - np.sum(pole * d, axis=-1, keepdims=True) * d
    p = normalize(np.where(np.linalg.norm(p, axis=-1, keepdims=True) < 1e-6, np.cross(d, [0, 0, 1.0]), p))
    mid = root + l1 * (cos_a * d + sin_a * p)
    end = root + reach * d
    hinge = normalize(np.cross(p, d))
    return mid, end, hinge, reached


def hand_rotation(limbs: Limbs, finger_dir: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """(…, 2, 3, 3) wrist global rotations: capsule axis along ``finger_dir``, palm facing ``-normal``.

    ``finger_dir`` and ``normal`` are (…, 2, 3) (left, right). With the palm
    normal chosen orthogonal to the hand joint's off-axis offset, the hand joint
    lies in the plane through the capsule axis parallel to the surface, so hand
    joint and capsule axis are both PALM_OFFSET from a flat surface.
    """
    return align(limbs.hand_axis, limbs.palm, finger_dir, -normal)


def wrist_from_hand(limbs: Limbs, hand_pos: np.ndarray, wrist_rot: np.ndarray) -> np.ndarray:
    """Wrist positions that put the hand joints at ``hand_pos`` for the given wrist rotations."""
    off = limbs.offsets[list(_HAND)]  # (2, 3)
    return hand_pos - np.einsum("...ij,...j->...i", wrist_rot, np.broadcast_to(off, hand_pos.shape))


def hand_capsule_points(limbs: Limbs, wrist_pos: np.ndarray, wrist_rot: np.ndarray, n_axis: int = 9,
                        n_ring: int = 8) -> np.ndarray:
    """(…, 2, M, 3) points on the hand capsules (both hands), matching body.py's hand part."""
    off = limbs.offsets[list(_HAND)] + np.array([[0, HAND_PAD, 0], [0, -HAND_PAD, 0]])  # wrist-local end
    s = np.linspace(0.0, 1.0, n_axis)
    ang = np.linspace(0, 2 * np.pi, n_ring, endpoint=False)
    pts = []
    for side in (0, 1):
        axis = limbs.hand_axis[side]
        u = normalize(np.cross(axis, [0.3, 0.5, 0.8]))
        v = np.cross(axis, u)
        ring = HAND_RADIUS * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v)
        line = s[:, None] * off[side]
        local = (line[:, None, :] + ring[None]).reshape(-1, 3)
        caps = off[side] + HAND_RADIUS * axis  # tip
        local = np.concatenate([local, caps[None], -HAND_RADIUS * axis[None]])
        pts.append(local)
    local = np.stack(pts)  # (2, M, 3)
    return wrist_pos[..., None, :] + np.einsum("...ij,...mj->...mi", wrist_rot, local)


# --- numpy forward kinematics ----------------------------------------------------------

def fk_numpy(root: np.ndarray, global_rot: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(…, 24, 3) joints from (…, 3) root and (…, 22, 3, 3) *global* rotations."""
    joints = np.zeros(global_rot.shape[:-3] + (sk.NUM_JOINTS, 3))
    joints[..., 0, :] = root
    for j in range(1, sk.NUM_JOINTS):
        p = sk.PARENTS[j]
        joints[..., j, :] = joints[..., p, :] + np.einsum("...ij,j->...i", global_rot[..., p, :, :], offsets[j])
    return joints


def global_to_local(global_rot: np.ndarray) -> np.ndarray:
    local = np.empty_like(global_rot)
    local[..., 0, :, :] = global_rot[..., 0, :, :]
    parents = np.array(sk.PARENTS[1:sk.NUM_ROTATED_JOINTS])
    local[..., 1:, :, :] = np.einsum("...kji,...kjl->...kil", global_rot[..., parents, :, :],
                                     global_rot[..., 1:, :, :])
    return local


def torso_rotations(yaw, bend, lean=None, twist=None):
    """Global rotations of pelvis, spine1..3 for a heading, a forward trunk bend (rad), lateral lean, twist."""
    yaw = np.asarray(yaw, np.float64)
    bend = np.asarray(bend, np.float64)
    lean = np.zeros_like(bend) if lean is None else np.asarray(lean, np.float64)
    twist = np.zeros_like(bend) if twist is None else np.asarray(twist, np.float64)
    base = rot_z(yaw)
    pelvis = base @ rot_y(_PELVIS_BEND_SHARE * bend)
    spine_step = rot_y((1 - _PELVIS_BEND_SHARE) * bend / 3.0) @ rot_x(lean / 3.0) @ rot_z(twist / 3.0)
    s1 = pelvis @ spine_step
    s2 = s1 @ spine_step
    s3 = s2 @ spine_step
    return pelvis, s1, s2, s3


def shoulder_positions(offsets: np.ndarray, pelvis_pos, pelvis_rot, s1, s2, s3) -> np.ndarray:
    """(…, 2, 3) shoulder joints for the given pelvis/spine global rotations (collars rigid with spine3)."""
    o = offsets
    mv = lambda r, v: np.einsum("...ij,j->...i", r, v)  # noqa: E731
    spine1 = pelvis_pos + mv(pelvis_rot, o[3])
    spine2 = spine1 + mv(s1, o[6])
    spine3 = spine2 + mv(s2, o[9])
    out = []
    for side in (0, 1):
        collar = spine3 + mv(s3, o[_COLLAR[side]])
        out.append(collar + mv(s3, o[_SHOULDER[side]]))
    return np.stack(out, axis=-2)


def pelvis_backshift(drop, bend):
    """How far (m) the pelvis moves back over the heels when squatting / bending (balance)."""
    return 0.25 * np.asarray(drop) + 0.06 * np.sin(np.asarray(bend))


# --- gait -----------------------------------------------------------------------------------

@dataclass
class FootTracks:
    ankle: np.ndarray  # (T, 2, 3) ankle joint targets
    rot: np.ndarray  # (T, 2, 3, 3) ankle global rotations (foot orientation)
    planted: np.ndarray  # (T, 2) 1 while the foot is on the floor (stance, heel-off included)


def plan_gait(limbs: Limbs, root_xy: np.ndarray, yaw: np.ndarray, walk_segments, rng, *,
              stance_width: float = 0.0, step_height: float | None = None,
              first_foot: int | None = None) -> FootTracks:
    """Footsteps along a pelvis path.

    Outside ``walk_segments`` ([t0, t1) frame ranges) both feet stay planted.
    Inside one, the body takes alternating steps: each step is double support,
    heel-off (foot pitches about the planted toe), swing (ankle arcs to the new
    plant, lands flat) and double support again. New plants sit under the
    pelvis path a little ahead in time, so the stance foot never slides.
    """
    T = len(yaw)
    t = np.arange(T, dtype=np.float64)
    foot_body = limbs.foot_xy.copy()
    foot_body[:, 1] += np.array([1.0, -1.0]) * stance_width
    toe_off = limbs.offsets[list(_TOE)]  # (2, 3) ankle -> toe at rest
    lift = rng.uniform(0.05, 0.09) if step_height is None else step_height
    heel_pitch = rng.uniform(0.25, 0.45)  # rad, heel-off pitch about the toe

    def plant_at(frame_f, side):
        i = int(np.clip(round(frame_f), 0, T - 1))
        c, s = np.cos(yaw[i]), np.sin(yaw[i])
        fx, fy = foot_body[side]
        return np.array([root_xy[i, 0] + c * fx - s * fy, root_xy[i, 1] + s * fx + c * fy]), float(yaw[i])

    plants = [plant_at(0, 0), plant_at(0, 1)]
    ankle = np.zeros((T, 2, 3))
    foot_yaw = np.zeros((T, 2))
    pitch = np.zeros((T, 2))
    planted = np.ones((T, 2))
    # Default: every frame uses the foot's current plant (filled progressively).
    events = []  # (side, a, b, (xy0,yaw0), (xy1,yaw1))
    next_foot = first_foot
    for (t0, t1) in walk_segments:
        t0, t1 = int(t0), int(min(t1, T - 1))
        if t1 - t0 < 8:
            continue
        seg = root_xy[t0:t1 + 1]
        dist = float(np.linalg.norm(np.diff(seg, axis=0), axis=-1).sum())
        dyaw = float(np.abs(np.diff(np.unwrap(yaw[t0:t1 + 1]))).sum())
        duration = t1 - t0
        n = int(max(2, np.ceil(dist / 0.36), np.ceil(dyaw / 0.6), round(duration / 17.0)))
        n = min(n, max(2, duration // 7))
        D = duration / n
        if next_foot is None:
            # Turning left: lead with the left foot; otherwise the foot farther behind.
            turn = float(np.unwrap(yaw[t0:t1 + 1])[-1] - yaw[t0])
            if abs(turn) > 0.2:
                side = 0 if turn > 0 else 1
            else:
                side = int(rng.integers(2))
        else:
            side = next_foot
        for k in range(n):
            start = t0 + k * D
            end = start + D
            tau = t1 if k >= n - 2 else min(t1, end + 0.5 * D)
            new = plant_at(tau, side)
            a, b = start + 0.1 * D, end - 0.1 * D
            events.append((side, a, b, plants[side], new))
            plants[side] = new
            side = 1 - side
        next_foot = side
    # Rasterise: for each foot, its plant before/after events, swing inside.
    for side in (0, 1):
        evs = [e for e in events if e[0] == side]
        cur = plant_at(0, side)
        bounds = []
        for (_, a, b, p0, p1) in evs:
            bounds.append((a, b, p0, p1))
        xy = np.zeros((T, 2))
        fy = np.zeros(T)
        xy[:] = cur[0]
        fy[:] = cur[1]
        for (a, b, p0, p1) in bounds:
            after = t >= b
            xy[after] = p1[0]
            fy[after] = p1[1]
        ankle[:, side, :2] = xy
        ankle[:, side, 2] = ANKLE_HEIGHT
        foot_yaw[:, side] = fy
        for (a, b, p0, p1) in bounds:
            inside = (t >= a) & (t < b)
            if not inside.any():
                continue
            s = (t[inside] - a) / (b - a)
            y0 = p0[1]
            y1 = y0 + wrap_angle(p1[1] - y0)
            R0 = rot_z(y0)
            toe0 = np.array([p0[0][0], p0[0][1], ANKLE_HEIGHT]) + R0 @ toe_off[side]
            heel = s < 0.2
            # heel-off: pitch about the planted toe
            th = heel_pitch * smoothstep(s[heel] / 0.2)
            Rh = rot_z(np.full(th.shape, y0)) @ rot_y(th)
            anc_h = toe0 - np.einsum("nij,j->ni", Rh, toe_off[side])
            # swing
            u = (s[~heel] - 0.2) / 0.8
            R_off = rot_z(y0) @ rot_y(heel_pitch)
            a0 = toe0 - R_off @ toe_off[side]
            a1 = np.array([p1[0][0], p1[0][1], ANKLE_HEIGHT])
            h = smoothstep(np.minimum(u / 0.85, 1.0))
            pos = a0 + (a1 - a0) * h[:, None]
            pos[:, 2] = a0[2] + (a1[2] - a0[2]) * smoothstep(u) + lift * np.sin(np.pi * u) ** 1.5
            idx = np.nonzero(inside)[0]
            ih, isw = idx[heel], idx[~heel]
            ankle[ih, side] = anc_h
            pitch[ih, side] = th
            foot_yaw[ih, side] = y0
            ankle[isw, side] = pos
            pitch[isw, side] = heel_pitch * (1 - smoothstep(u / 0.75))
            foot_yaw[isw, side] = y0 + (y1 - y0) * smoothstep(u)
            planted[isw, side] = 0.0
    rot = rot_z(foot_yaw) @ rot_y(pitch)
    return FootTracks(ankle=ankle, rot=rot, planted=planted)


# --- whole-body solve ------------------------------------------------------------------

@dataclass
class PoseResult:
    root_pos: np.ndarray  # (T, 3)
    local_rot: np.ndarray  # (T, 22, 3, 3)
    global_rot: np.ndarray  # (T, 22, 3, 3)
    joints: np.ndarray  # (T, 24, 3) numpy FK of the same rotations
    arm_reached: np.ndarray  # (T, 2)
    leg_reached: np.ndarray  # (T, 2)
    wrist_target: np.ndarray  # (T, 2, 3) the blended wrist targets actually solved for
    wrist_rot: np.ndarray  # (T, 2, 3, 3)


def hanging_arms(limbs: Limbs, shoulder: np.ndarray, yaw: np.ndarray, swing: np.ndarray):
    """Relaxed arm wrist targets and rotations: hanging beside the thighs, swinging by ``swing`` (m)."""
    T = len(yaw)
    base = rot_z(yaw)
    L = limbs.arm_length
    local = np.zeros((T, 2, 3))
    local[..., 0] = 0.03 + swing
    local[..., 1] = np.array([0.07, -0.07])
    local[..., 2] = -np.sqrt(np.maximum((0.94 * L) ** 2 - local[..., 0] ** 2 - local[..., 1] ** 2, 0.01))
    wrist = shoulder + np.einsum("tij,tsj->tsi", base, local)
    down = normalize(wrist - shoulder)
    out = np.einsum("tij,sj->tsi", base, np.array([[0, 1.0, 0], [0, -1.0, 0]]))
    rot = hand_rotation(limbs, down + 0.15 * np.einsum("tij,j->ti", base, [1.0, 0, 0])[:, None], out)
    return wrist, rot


def solve_pose(limbs: Limbs, *, root_xy, yaw, drop, bend, feet: FootTracks, hand_pos=None, hand_rot=None,
               arm_weight=None, arm_swing=None, lean=None, twist=None, pelvis_sway=None) -> PoseResult:
    """Root translation + local rotations for a body plan (all arrays per frame).

    root_xy: (T, 2) body location on the floor (between the feet when standing).
    yaw: (T,) heading. drop: (T,) squat depth (m). bend: (T,) trunk pitch (rad).
    feet: ankle targets. hand_pos/hand_rot: (T, 2, 3)/(T, 2, 3, 3) hand-joint
    targets and wrist rotations, blended with relaxed arms by arm_weight (T, 2).
    """
    o = limbs.offsets
    T = len(yaw)
    yaw = np.asarray(yaw, np.float64)
    drop = np.asarray(drop, np.float64)
    bend = np.asarray(bend, np.float64)
    pelvis_rot, s1, s2, s3 = torso_rotations(yaw, bend, lean, twist)
    base = rot_z(yaw)
    fwd = base[..., :, 0]
    left = base[..., :, 1]
    back = pelvis_backshift(drop, bend)
    pelvis_xy = root_xy - back[:, None] * fwd[:, :2]
    if pelvis_sway is not None:
        pelvis_xy = pelvis_xy + pelvis_sway[:, None] * left[:, :2]
    # Pelvis height: the nominal squat height, lowered wherever the legs could not reach.
    nominal = limbs.standing_height - drop
    hip_off = np.einsum("tij,sj->tsi", pelvis_rot, o[list(_HIP)])  # (T, 2, 3)
    hip_xy = pelvis_xy[:, None] + hip_off[..., :2]
    dxy = np.linalg.norm(hip_xy - feet.ankle[..., :2], axis=-1)
    L = LEG_REACH * limbs.leg_length * 0.995
    limit = feet.ankle[..., 2] - hip_off[..., 2] + np.sqrt(np.maximum(L ** 2 - dxy ** 2, 0.0))
    target_z = np.minimum(nominal, limit.min(axis=1))
    pelvis_z = erode_blur(target_z, 9)
    root = np.concatenate([pelvis_xy, pelvis_z[:, None]], axis=-1)

    G = np.zeros((T, sk.NUM_ROTATED_JOINTS, 3, 3))
    G[:] = np.eye(3)
    G[:, 0], G[:, 3], G[:, 6], G[:, 9] = pelvis_rot, s1, s2, s3
    # neck/head compensate part of the bend so the gaze stays ahead/down
    G[:, 12] = s3 @ rot_y(-0.35 * bend)
    G[:, 15] = G[:, 12] @ rot_y(-0.2 * bend)
    G[:, 13] = s3
    G[:, 14] = s3

    # Legs
    hip = root[:, None] + hip_off
    foot_fwd = feet.rot[..., :, 0]
    knee_pole = normalize(foot_fwd + np.array([0, 0, 0.05]))
    knee, ank, hinge, leg_reached = two_bone_ik(hip, feet.ankle, limbs.thigh, limbs.shin, knee_pole, LEG_REACH)
    rest_hinge = np.array([0.0, 1.0, 0.0])
    for s in (0, 1):
        G[:, _HIP[s]] = align(o[_KNEE[s]], rest_hinge, knee[:, s] - hip[:, s], hinge[:, s])
        G[:, _KNEE[s]] = align(o[_ANKLE[s]], rest_hinge, ank[:, s] - knee[:, s], hinge[:, s])
        G[:, _ANKLE[s]] = feet.rot[:, s]

    # Arms
    shoulder = shoulder_positions(o, root, pelvis_rot, s1, s2, s3)
    swing = np.zeros((T, 2)) if arm_swing is None else arm_swing
    wrist_hang, rot_hang = hanging_arms(limbs, shoulder, yaw, swing)
    if hand_pos is None:
        wrist_t, rot_t = wrist_hang, rot_hang
    else:
        w = np.zeros((T, 2)) if arm_weight is None else np.asarray(arm_weight, np.float64)
        wrist_goal = wrist_from_hand(limbs, hand_pos, hand_rot)
        wrist_t = wrist_hang + (wrist_goal - wrist_hang) * w[..., None]
        rot_t = _slerp(rot_hang, hand_rot, w)
        # exact where w == 1 (avoid slerp round-off)
        full = w >= 1.0
        rot_t[full] = hand_rot[full]
        wrist_t[full] = wrist_goal[full]
    side_sign = np.array([1.0, -1.0])
    elbow_pole = normalize(-0.35 * fwd[:, None] + 0.6 * side_sign[None, :, None] * left[:, None]
                           + np.array([0, 0, -0.75]))
    elbow, wr, hinge_a, arm_reached = two_bone_ik(shoulder, wrist_t, limbs.upper_arm, limbs.forearm,
                                                  elbow_pole, ARM_REACH)
    for s, rh in ((0, np.array([0, 0, -1.0])), (1, np.array([0, 0, 1.0]))):
        G[:, _SHOULDER[s]] = align(o[_ELBOW[s]], rh, elbow[:, s] - shoulder[:, s], hinge_a[:, s])
        G[:, _ELBOW[s]] = align(o[_WRIST[s]], rh, wr[:, s] - elbow[:, s], hinge_a[:, s])
        G[:, _WRIST[s]] = rot_t[:, s]
    # toes: local identity (global = ankle)
    G[:, _TOE[0]] = G[:, _ANKLE[0]]
    G[:, _TOE[1]] = G[:, _ANKLE[1]]
    local = global_to_local(G)
    joints = fk_numpy(root, G, o)
    return PoseResult(root_pos=root, local_rot=local, global_rot=G, joints=joints, arm_reached=arm_reached,
                      leg_reached=leg_reached, wrist_target=wrist_t, wrist_rot=rot_t)


def _slerp(ra: np.ndarray, rb: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Batched rotation-matrix slerp (numpy, via axis-angle of ra^T rb)."""
    rel = np.swapaxes(ra, -1, -2) @ rb
    cos = np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1) / 2, -1.0, 1.0)
    ang = np.arccos(cos)
    axis = np.stack([rel[..., 2, 1] - rel[..., 1, 2], rel[..., 0, 2] - rel[..., 2, 0],
                     rel[..., 1, 0] - rel[..., 0, 1]], axis=-1)
    sin = np.sin(ang)
    small = sin < 1e-6
    axis = axis / np.where(small, 1.0, 2 * sin)[..., None]
    # near pi: fall back to the largest diagonal column
    near_pi = small & (ang > 3.0)
    if np.any(near_pi):
        d = (np.diagonal(rel, axis1=-2, axis2=-1) + 1) / 2
        alt = normalize(np.sqrt(np.maximum(d, 0)))
        axis = np.where(near_pi[..., None], alt, axis)
    axis = np.where((small & ~near_pi)[..., None], 0.0, axis)
    a = ang * w
    return ra @ _axis_angle(axis, a)


def _axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    axis = normalize(axis)
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    c, s = np.cos(angle), np.sin(angle)
    C = 1 - c
    R = np.empty(angle.shape + (3, 3))
    R[..., 0, 0] = c + x * x * C
    R[..., 0, 1] = x * y * C - z * s
    R[..., 0, 2] = x * z * C + y * s
    R[..., 1, 0] = y * x * C + z * s
    R[..., 1, 1] = c + y * y * C
    R[..., 1, 2] = y * z * C - x * s
    R[..., 2, 0] = z * x * C - y * s
    R[..., 2, 1] = z * y * C + x * s
    R[..., 2, 2] = c + z * z * C
    zero = np.linalg.norm(np.asarray(axis), axis=-1) < 1e-9
    if np.any(zero):
        R[zero] = np.eye(3)
    return R


# --- posture planning ----------------------------------------------------------------------

_DROPS = np.linspace(0.0, 0.65, 14)
_BENDS = np.radians(np.linspace(0.0, 110.0, 23))
# Reaching low, people squat before they fold: a posture whose head joint is less than
# _HEAD_CLEARANCE_M above the pelvis costs _HEAD_CLEARANCE_COST per metre short of it
# (a 0.35 m squat costs 1), so the planner bends the knees and keeps the torso up unless
# only a fold reaches the target.
_HEAD_CLEARANCE_M = 0.30  # metres, head joint above the pelvis joint
_HEAD_CLEARANCE_COST = 40.0  # cost per metre below _HEAD_CLEARANCE_M
_OBSTACLE_COST = 60.0  # cost per metre of knees, thighs, chest or head inside the object


def _head_above_pelvis(offsets: np.ndarray, bend: np.ndarray) -> np.ndarray:
    """Height (m) of the head joint above the pelvis for trunk bends ``bend`` (G,), as solve_pose poses them."""
    pr, s1, s2, s3 = torso_rotations(np.zeros_like(bend), bend)
    up = lambda r, v: np.einsum("...j,j->...", r[..., 2, :], v)  # noqa: E731 - z of r @ v
    head_rot = s3 @ rot_y(-0.35 * bend)
    return (up(pr, offsets[3]) + up(s1, offsets[6]) + up(s2, offsets[9]) + up(s3, offsets[12])
            + up(head_rot, offsets[15]))


def _posture_probes(limbs: Limbs, D, B, pelvis, pr, s1, s2, s3):
    """Body-frame probe points (G, K, 3) and radii (K,) of each grid posture: knees, thighs, shins,
    pelvis front, chest, head -- the parts that run into an object in front when squatting/bending."""
    o = limbs.offsets
    mv = lambda r, v: np.einsum("...ij,j->...i", r, v)  # noqa: E731
    hips = np.stack([pelvis + mv(pr, o[_HIP[0]]), pelvis + mv(pr, o[_HIP[1]])], -2)  # (G, 2, 3)
    ank = np.zeros(hips.shape)
    ank[..., :2] = limbs.foot_xy
    ank[..., 2] = ANKLE_HEIGHT
    pole = np.broadcast_to(np.array([1.0, 0, 0.05]), hips.shape)
    knee, _, _, _ = two_bone_ik(hips, ank, limbs.thigh, limbs.shin, pole, LEG_REACH)
    spine1 = pelvis + mv(pr, o[3])
    spine2 = spine1 + mv(s1, o[6])
    spine3 = spine2 + mv(s2, o[9])
    neck = spine3 + mv(s3, o[12])
    head = neck + mv(s3, o[15] + np.array([0.02, 0, 0.06]))
    pts = [knee[:, 0], knee[:, 1], (knee[:, 0] + hips[:, 0]) / 2, (knee[:, 1] + hips[:, 1]) / 2,
           (knee[:, 0] + ank[:, 0]) / 2, (knee[:, 1] + ank[:, 1]) / 2, spine2, spine3, head]
    radii = np.array([0.05, 0.05, 0.07, 0.07, 0.05, 0.05, 0.11, 0.12, 0.09])
    return np.stack(pts, 1), radii


def plan_posture(limbs: Limbs, root_xy, yaw, wrist_goal, active, *, smooth_sigma: float = 3.0,
                 rest_bend: float = 0.0, obstacle=None, stride: int = 2, upright: bool = True):
    """Per-frame squat depth and trunk bend that bring the shoulders within reach of the wrist goals.

    wrist_goal: (T, 2, 3); active: (T, 2) bool, hands that must reach. Returns
    (drop (T,), bend (T,), feasible (T,) bool). The cheapest grid posture (least
    bend/squat with comfortable reach, penalised where knees/thighs/chest/head
    would enter the object via ``obstacle``, and with ``upright`` where the head would
    come within _HEAD_CLEARANCE_M of the pelvis height) is chosen on every ``stride``-th
    active frame, interpolated between them, and smoothed in time.
    """
    T = len(yaw)
    act = active.any(-1)
    drop = np.zeros(T)
    bend = np.full(T, float(rest_bend))
    feasible = np.ones(T, bool)
    act_idx = np.nonzero(act)[0]
    if len(act_idx) == 0:
        return drop, bend, feasible
    sel = np.unique(np.concatenate([act_idx[::stride], act_idx[-1:]]))
    n = len(sel)
    D, B = np.meshgrid(_DROPS, _BENDS, indexing="ij")
    D, B = D.ravel(), B.ravel()  # (G,)
    # Shoulders of every grid posture in the body frame (heading 0, root at the origin)...
    pr, s1, s2, s3 = torso_rotations(np.zeros_like(B), B)
    pelvis = np.stack([-pelvis_backshift(D, B), np.zeros_like(D), limbs.standing_height - D - 0.01], -1)
    sh_local = shoulder_positions(limbs.offsets, pelvis, pr, s1, s2, s3)  # (G, 2, 3)
    # ...then placed at each selected frame's root and heading.
    c, s_ = np.cos(yaw[sel]), np.sin(yaw[sel])
    rxy = root_xy[sel]
    sh = np.empty((n,) + sh_local.shape)
    sh[..., 0] = rxy[:, 0, None, None] + c[:, None, None] * sh_local[..., 0] - s_[:, None, None] * sh_local[..., 1]
    sh[..., 1] = rxy[:, 1, None, None] + s_[:, None, None] * sh_local[..., 0] + c[:, None, None] * sh_local[..., 1]
    sh[..., 2] = sh_local[..., 2]
    act_s = active[sel]
    ratio = np.linalg.norm(wrist_goal[sel][:, None] - sh, axis=-1) / limbs.arm_length  # (n, G, 2)
    ok = ((ratio <= PLAN_ARM_REACH) & (ratio >= 0.3)) | ~act_s[:, None, :]
    feasible_g = ok.all(-1)
    fold = np.maximum(_HEAD_CLEARANCE_M - _head_above_pelvis(limbs.offsets, B), 0.0) if upright else 0.0
    cost = (D / 0.35 + np.abs(B - rest_bend) + _HEAD_CLEARANCE_COST * fold)[None] + np.where(
        act_s[:, None, :], np.maximum(ratio - 0.82, 0) * 8 + np.maximum(0.5 - ratio, 0) * 4, 0).sum(-1)
    if obstacle is not None:
        # obstacle(frames, points (F, N, 3) world) -> signed distances (F, N)
        probes, radii = _posture_probes(limbs, D, B, pelvis, pr, s1, s2, s3)  # (G, K, 3)
        sub = np.arange(0, n, 2)
        K = probes.shape[1]
        pw = np.empty((len(sub), len(D), K, 3))
        cs, sn = c[sub][:, None, None], s_[sub][:, None, None]
        pw[..., 0] = rxy[sub, 0, None, None] + cs * probes[..., 0] - sn * probes[..., 1]
        pw[..., 1] = rxy[sub, 1, None, None] + sn * probes[..., 0] + cs * probes[..., 1]
        pw[..., 2] = probes[..., 2]
        sd = obstacle(sel[sub], pw.reshape(len(sub), -1, 3)).reshape(len(sub), len(D), K)
        depth = np.maximum(radii - 0.015 - sd, 0.0).max(-1)  # (len(sub), G)
        cost = cost + _OBSTACLE_COST * depth[np.minimum(np.arange(n) // 2, len(sub) - 1)]
    cost = np.where(feasible_g, cost, np.inf)
    best = np.argmin(cost, axis=1)
    feas_s = np.isfinite(cost[np.arange(n), best])
    d_s = np.where(feas_s, D[best], _DROPS[-1])
    b_s = np.where(feas_s, B[best], _BENDS[-1] * 0.75)
    drop[act_idx] = np.interp(act_idx, sel, d_s)
    bend[act_idx] = np.interp(act_idx, sel, b_s)
    feasible[sel] = feas_s
    return gaussian_smooth(drop, smooth_sigma), gaussian_smooth(bend, smooth_sigma), feasible
