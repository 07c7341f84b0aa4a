"""The interaction types of the procedural generator: scripts and their execution.

Each interaction script decides, for one object and one body, the object
trajectory first (resting on the floor whenever it is not held), then the body
path (where the person walks, faces, squats), the grasp points (fixed in the
object frame) and the contact intervals. :func:`execute` turns a script into
a body pose: hand targets follow the grasps rigidly, a posture planner bends
the trunk/knees until the shoulders can reach, a gait planner places the feet,
and analytic IK does the rest (motion.solve_pose).

The scripts themselves live one per interaction type in
:mod:`genhoi_core.data.types` (the registry, by name); this module holds the
shared machinery they are built from.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from genhoi_core.data import motion as M
from genhoi_core.data.objects import LibraryObject
from genhoi_core.geometry.support import SupportBox

APPROACH_OFFSET = 0.10  # m; hands come in (and leave) along the surface normal from this far
REACH_FRAMES = (13, 18)  # frames from relaxed arm to contact
MIN_HAND_SURFACE = 0.02  # m; planned hand joint distance to the surface must be in
MAX_HAND_SURFACE = 0.04  # m;   [MIN, MAX] (the 5 cm contact rule with margin)
MAX_CAPSULE_PENETRATION = 0.004  # m; planned hand-capsule penetration into the object
TOP_MAX = 1.3  # m; a lifted object's top stays below this (it would hit the head)
TALL_OBJECT = 0.45  # m; taller objects are lifted only a little (a chair, a table, a bin)
FINGER_HINT_WEIGHT = 0.35  # weight of the per-style finger direction against the arm direction


class PlanError(Exception):
    """This attempt cannot be realised (no grasp, unreachable...); the generator retries."""


@dataclass
class Grasp:
    side: int  # 0 left hand, 1 right hand
    hand_local: np.ndarray  # (3,) hand-joint position, object frame
    rot_local: np.ndarray  # (3, 3) wrist rotation, object frame
    point_local: np.ndarray  # (3,) surface point
    normal_local: np.ndarray  # (3,) outward normal at the point


@dataclass
class Script:
    """Everything an interaction decides; per-frame arrays have T rows."""

    interaction: str
    root_xy: np.ndarray  # (T, 2)
    yaw: np.ndarray  # (T,)
    walk_segments: list
    obj_pos: np.ndarray  # (T, 3)
    obj_rot: np.ndarray  # (T, 3, 3)
    grasps: list  # [Grasp | None, Grasp | None] for left/right
    contact: list  # [(c0, c1) | None, (c0, c1) | None]; hand in contact for c0 <= t < c1
    reach: int = 15
    params: dict = field(default_factory=dict)  # for the text: direction, side, turn...
    foot: "FootDrive | None" = None  # a foot that leaves the gait to touch/drive the object (kick)
    support: SupportBox | None = None  # the box the object ends on (place_at_height)


@dataclass
class FootDrive:
    """One foot's ankle path while it leaves the gait: it swings to the object, drives it, comes back.

    ``ankle`` (T, 3) world targets are used where ``active``; the foot is off the floor there, and in
    contact with the object for ``contact[0] <= t < contact[1]`` (the object moves only then).
    """

    side: int  # 0 left foot, 1 right foot
    ankle: np.ndarray  # (T, 3)
    active: np.ndarray  # (T,) bool
    contact: tuple  # (c0, c1)


# --- helpers ---------------------------------------------------------------------------------

def min_jerk(u):
    u = np.clip(u, 0.0, 1.0)
    return u ** 3 * (10 - 15 * u + 6 * u ** 2)


def arc_path(start_xy, heading, length, turn, n, *, backwards=False):
    """n+1 samples of an arc of ``length`` m turning by ``turn`` rad, min-jerk timing.

    Returns (xy (n+1, 2), travel_heading (n+1,)). ``heading`` is the travel direction.
    """
    u = min_jerk(np.linspace(0, 1, n + 1))
    s = u * length
    if abs(turn) < 1e-6:
        th = np.full_like(s, heading)
        xy = np.asarray(start_xy) + s[:, None] * np.array([np.cos(heading), np.sin(heading)])
        return xy, th
    k = turn / length
    th = heading + k * s
    x = start_xy[0] + (np.sin(th) - np.sin(heading)) / k
    y = start_xy[1] - (np.cos(th) - np.cos(heading)) / k
    return np.stack([x, y], -1), th


def floor_pose(obj: LibraryObject, xy, yaw):
    rot = M.rot_z(yaw)
    return np.array([xy[0], xy[1], obj.rest_height(rot)]), rot


def _to_body(points, root_xy, yaw):
    """World points (..., 3) into the body frame at root_xy/yaw (z unchanged)."""
    c, s = np.cos(yaw), np.sin(yaw)
    d = points[..., :2] - np.asarray(root_xy)
    out = np.array(points, dtype=np.float64, copy=True)
    out[..., 0] = c * d[..., 0] + s * d[..., 1]
    out[..., 1] = -s * d[..., 0] + c * d[..., 1]
    return out


def _dir_to_body(vectors, yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.array(vectors, dtype=np.float64, copy=True)
    out[..., 0] = c * vectors[..., 0] + s * vectors[..., 1]
    out[..., 1] = -s * vectors[..., 0] + c * vectors[..., 1]
    return out


def _tangent(pref, normal):
    t = pref - np.sum(pref * normal, -1, keepdims=True) * normal
    return t / np.maximum(np.linalg.norm(t, axis=-1, keepdims=True), 1e-9)


class Planner:
    """Grasp selection and validation for one object and body."""

    def __init__(self, obj: LibraryObject, limbs: M.Limbs):
        self.obj = obj
        self.limbs = limbs
        self.cand_p, self.cand_n = obj.candidates()

    def object_height(self, rot):
        z = (self.obj.vertices @ rot.T)[:, 2]
        return float(z.max() - z.min())

    def choose(self, *, side, pos, rot, root_xy, yaw, normal_dir, finger_pref, band, target_xy=None,
               rng, k=12, pair_with=None, exclude_near=None):
        """Best valid grasp for one hand. normal_dir/finger_pref/target_xy are in the body frame.

        band: (lo, hi) fractions of the object height (from its lowest point).
        target_xy: preferred body-frame (x, y) of the contact point.
        pair_with: a Grasp of the other hand to mirror (same height, similar x).
        """
        P = self.cand_p @ rot.T + pos
        N = self.cand_n @ rot.T
        Pb = _to_body(P, root_xy, yaw)
        Nb = _dir_to_body(N, yaw)
        zmin = float((self.obj.vertices @ rot.T)[:, 2].min() + pos[2])
        height = self.object_height(rot)
        frac = (P[:, 2] - zmin) / max(height, 1e-6)
        align = Nb @ normal_dir
        ok = (align > 0.8) & (frac >= band[0] - 1e-6) & (frac <= band[1] + 1e-6)
        if exclude_near is not None:
            ok &= np.linalg.norm(P - exclude_near, axis=-1) > 0.12
        idx = np.nonzero(ok)[0]
        if len(idx) == 0:
            return None
        score = (1.0 - align[idx]) * 2.0
        if target_xy is not None:
            score += np.linalg.norm(Pb[idx, :2] - np.asarray(target_xy), axis=-1)
        if pair_with is not None:
            other = _to_body((rot @ pair_with.point_local + pos)[None], root_xy, yaw)[0]
            score += 2.0 * np.abs(Pb[idx, 2] - other[2]) + 1.0 * np.abs(Pb[idx, 0] - other[0])
        score += 0.02 * rng.random(len(idx))  # break ties differently per seed
        order = idx[np.argsort(score)][:k]
        yaw_R = M.rot_z(yaw)
        hint = yaw_R @ np.asarray(finger_pref, np.float64)
        for i in order:
            # fingers continue the arm: tangent part of (hand - estimated shoulder), nudged by the style hint
            H = P[i] + M.PALM_OFFSET * N[i]
            sh_b = np.array([0.05, 0.19 if side == 0 else -0.19, np.clip(H[2] + 0.5, 0.75, 1.4)])
            sh = np.array([*root_xy, 0.0]) + yaw_R @ sh_b
            pref_w = M.normalize(H - sh) + FINGER_HINT_WEIGHT * hint
            g = self._make_grasp(side, self.cand_p[i], self.cand_n[i], rot, pos, pref_w)
            if g is not None and self.valid(g, rot, pos):
                return g
        return None

    def _make_grasp(self, side, p_local, n_local, rot, pos, pref_world):
        n_w = rot @ n_local
        f = _tangent(pref_world, n_w)
        if np.linalg.norm(pref_world - np.dot(pref_world, n_w) * n_w) < 0.2:
            f = _tangent(np.array([0, 0, -1.0]) if abs(n_w[2]) < 0.9 else np.array([1.0, 0, 0]), n_w)
        fingers = np.zeros((2, 3))
        normals = np.zeros((2, 3))
        fingers[side], normals[side] = f, n_w
        fingers[1 - side], normals[1 - side] = f, n_w  # unused slot
        R_w = M.hand_rotation(self.limbs, fingers, normals)[side]
        hand_w = rot @ p_local + pos + M.PALM_OFFSET * n_w
        return Grasp(side=side, hand_local=rot.T @ (hand_w - pos), rot_local=rot.T @ R_w,
                     point_local=p_local.copy(), normal_local=n_local.copy())

    def capsule_local(self, g: Grasp):
        """Hand capsule points of a grasp, object frame."""
        wrist = M.wrist_from_hand(self.limbs, np.stack([g.hand_local] * 2), np.stack([g.rot_local] * 2))
        pts = M.hand_capsule_points(self.limbs, wrist, np.stack([g.rot_local] * 2))
        return pts[g.side]

    def valid(self, g: Grasp, rot, pos) -> bool:
        pts = self.capsule_local(g)
        world = pts @ rot.T + pos
        if world[:, 2].min() < -0.005:  # capsule above the floor
            return False
        hand_sd = float(self.obj.sdf(g.hand_local[None])[0])
        if not MIN_HAND_SURFACE <= hand_sd <= MAX_HAND_SURFACE:
            return False
        return bool(self.obj.sdf(pts).min() >= -MAX_CAPSULE_PENETRATION)


# --- scripts --------------------------------------------------------------------------------

def _frames(T, base):
    return max(1, int(round(base * T / 120.0)))


def _approach_path(rng, T, stand_xy, psi, max_frames, min_dist=0.4, max_dist=1.4):
    """Optional walk-in that ends at stand_xy facing psi. Returns (xy, yaw, n_frames)."""
    dist = float(rng.uniform(min_dist, max_dist))
    speed = float(rng.uniform(0.7, 1.15))
    n = int(np.clip(round(dist / speed * 30.0), 18, max_frames))
    dist = min(dist, n / 30.0 * 1.2)
    turn = float(rng.uniform(-0.9, 0.9))
    # walk the arc backwards from the stand point, then reverse it in time
    xy, th = arc_path(stand_xy, psi + np.pi, dist, turn, n)
    xy, th = xy[::-1], th[::-1] + np.pi
    return xy, th, n


def _unwrap_yaw(yaw):
    return np.unwrap(yaw)


class ScriptBuilder:
    """Common state for building one interaction script."""

    def __init__(self, obj: LibraryObject, limbs: M.Limbs, rng, T: int):
        self.obj, self.limbs, self.rng, self.T = obj, limbs, rng, T
        self.planner = Planner(obj, limbs)
        self.root_xy = np.zeros((T, 2))
        self.yaw = np.zeros(T)
        self.obj_pos = np.zeros((T, 3))
        self.obj_rot = np.tile(np.eye(3), (T, 1, 1))
        self.walk = []
        self.params: dict = {}

    # geometry of the object seen from the body
    def setup(self, *, gap_range, approach_choices=None, lateral_max=0.4, lateral_offset=0.0, long_lateral=False):
        rng = self.rng
        obj = self.obj
        ext = obj.extent
        if approach_choices is None and obj.category == "chair" and rng.random() < 0.8:
            approach_choices = (0,)  # chairs are mostly handled from behind the backrest
        choices = approach_choices if approach_choices is not None else (0, 1, 2, 3)
        valid = []
        for a in choices:
            lateral = ext[1] if a % 2 == 0 else ext[0]
            depth = ext[0] if a % 2 == 0 else ext[1]
            if lateral / 2 <= lateral_max and (not long_lateral or lateral >= depth - 1e-9):
                valid.append(a)
        if not valid:
            raise PlanError("object too wide for a two-hand grasp from any side")
        alpha = valid[int(rng.integers(len(valid)))] * np.pi / 2 + rng.uniform(-0.12, 0.12)
        psi = float(rng.uniform(-np.pi, np.pi))  # body heading at the object
        obj_yaw = psi + alpha
        pos0, rot0 = floor_pose(obj, np.zeros(2), obj_yaw)
        # near-face distance along the heading, from the object centre
        vb = _dir_to_body(obj.vertices @ rot0.T, psi)
        depth_near = -float(vb[:, 0].min())
        gap = float(rng.uniform(*gap_range))
        obj_xy = np.array([rng.uniform(-1.5, 1.5), rng.uniform(-1.5, 1.5)])
        fwd = np.array([np.cos(psi), np.sin(psi)])
        left = np.array([-np.sin(psi), np.cos(psi)])
        stand = obj_xy - fwd * (depth_near + gap) - left * lateral_offset
        pos0[:2] = obj_xy
        self.psi, self.stand, self.pos0, self.rot0 = psi, stand, pos0, rot0
        self.fwd, self.left = fwd, left
        self.obj_pos[:] = pos0
        self.obj_rot[:] = rot0
        self.root_xy[:] = stand
        self.yaw[:] = psi
        return psi, stand

    def walk_in(self, max_frames, prob=0.6, min_dist=0.4, max_dist=1.4):
        """Maybe start away from the object and walk to the stand point; returns arrival frame."""
        if self.rng.random() >= prob or max_frames < 18:
            return 0
        xy, th, n = _approach_path(self.rng, self.T, self.stand, self.psi, max_frames, min_dist, max_dist)
        self.root_xy[:n + 1] = xy
        self.yaw[:n + 1] = th
        # heading: travel direction, then turn to face the object over the last frames
        travel = _unwrap_yaw(th)
        final = self.psi + 2 * np.pi * np.round((travel[-1] - self.psi) / (2 * np.pi))
        w = M.ramp(np.arange(n + 1), 0.6 * n, n)
        self.yaw[:n + 1] = travel * (1 - w) + final * w
        self.yaw[n + 1:] = final
        self.psi = float(final)
        self.walk.append((0, n))
        self.params["walk_in"] = True
        return n

    def rigid_with_body(self, t0, t1):
        """Object moves rigidly with the planar body frame over frames [t0, t1] (and stays after)."""
        R0, p0 = self.obj_rot[t0].copy(), self.obj_pos[t0].copy()
        Rb0 = M.rot_z(self.yaw[t0])
        for t in range(t0, self.T):
            Rb = M.rot_z(self.yaw[t])
            rel = Rb @ Rb0.T
            d = np.array([*(self.root_xy[t] - self.root_xy[t0]), 0.0])
            off = p0 - np.array([*self.root_xy[t0], 0.0])
            self.obj_pos[t] = np.array([*self.root_xy[t0], 0.0]) + d + rel @ off
            self.obj_rot[t] = rel @ R0

    def two_hand_grasp(self, t, style, band, *, finger_pref=None, normal_dirs=None, target_y=None):
        try:
            return self._two_hand_grasp(t, style, band, finger_pref=finger_pref, normal_dirs=normal_dirs,
                                        target_y=target_y)
        except PlanError:
            if style != "side":
                raise
            self.params["style"] = "top"  # thin or odd objects: palms down on the top instead
            return self._two_hand_grasp(t, "top", (0.0, 1.0))

    def _two_hand_grasp(self, t, style, band, *, finger_pref=None, normal_dirs=None, target_y=None):
        pos, rot = self.obj_pos[t], self.obj_rot[t]
        rx, yw = self.root_xy[t], self.yaw[t]
        pl = self.planner
        if style == "side":
            ndirs = normal_dirs or (np.array([0, 1.0, 0]), np.array([0, -1.0, 0]))
            pref = finger_pref if finger_pref is not None else np.array([0.6, 0, -0.8])
            centre = _to_body(pos[None], rx, yw)[0]
            near_x = float(_to_body(self.obj.vertices @ rot.T + pos, rx, yw)[:, 0].min())
            gx = min(centre[0] - 0.05, near_x + 0.25)  # long objects: grasp near the end facing the body
            tx = [(gx, None), (gx, None)]
        elif style == "push":
            ndirs = (np.array([-1.0, 0, 0]), np.array([-1.0, 0, 0]))
            pref = finger_pref if finger_pref is not None else np.array([0.0, 0, 0.0])
            centre = _to_body(pos[None], rx, yw)[0]
            ty = target_y if target_y is not None else 0.17
            tx = [(None, centre[1] + ty), (None, centre[1] - ty)]
        else:  # top
            ndirs = (np.array([0, 0, 1.0]), np.array([0, 0, 1.0]))
            pref = finger_pref if finger_pref is not None else np.array([1.0, 0, -0.1])
            centre = _to_body(pos[None], rx, yw)[0]
            ty = target_y if target_y is not None else 0.2
            tx = [(None, centre[1] + ty), (None, centre[1] - ty)]
            near_x = float(_to_body(self.obj.vertices @ rot.T + pos, rx, yw)[:, 0].min())
        grasps = [None, None]
        for side in (0, 1):
            txy = tx[side]
            target = None
            if txy[0] is not None:
                target = (txy[0], centre[1] + (0.3 if side == 0 else -0.3))
            elif txy[1] is not None:
                target = (centre[0] - 0.3 if style == "push" else min(centre[0], near_x + 0.1), txy[1])
            pw = grasps[0] if side == 1 else None
            excl = (rot @ grasps[0].point_local + pos) if side == 1 and grasps[0] is not None else None
            g = pl.choose(side=side, pos=pos, rot=rot, root_xy=rx, yaw=yw, normal_dir=ndirs[side],
                          finger_pref=pref, band=band, target_xy=target, rng=self.rng, pair_with=pw,
                          exclude_near=excl)
            if g is None:
                raise PlanError(f"no valid {style} grasp for the {'left' if side == 0 else 'right'} hand")
            grasps[side] = g
        return grasps

    def one_hand_grasp(self, t, side):
        """The object's one-hand grasp (its ``grasp.one_hand`` style) for hand ``side`` at frame t."""
        style = self.obj.grasp.one_hand
        sign = 1.0 if side == 0 else -1.0
        pl = self.planner
        pos, rot = self.obj_pos[t], self.obj_rot[t]
        centre_b = _to_body(pos[None], self.root_xy[t], self.yaw[t])[0]
        if style == "top":
            g = pl.choose(side=side, pos=pos, rot=rot, root_xy=self.root_xy[t], yaw=self.yaw[t],
                          normal_dir=np.array([0, 0, 1.0]), finger_pref=np.array([1.0, -0.25 * sign, 0]),
                          band=(0.0, 1.0), target_xy=centre_b[:2], rng=self.rng)
        else:
            g = pl.choose(side=side, pos=pos, rot=rot, root_xy=self.root_xy[t], yaw=self.yaw[t],
                          normal_dir=M.normalize(np.array([-1.0, 0.6 * sign, 0])),
                          finger_pref=np.array([0.2, 0, -1.0]), band=self.obj.grasp.one_hand_band, rng=self.rng)
        if g is None:
            raise PlanError("no one-hand grasp")
        return g

    def lifted_pose(self, t, *, height_range, toward=(0.0, 0.1), hand_max=1.25, clear_legs=False, min_lift=0.0):
        """Object pose lifted from its floor pose at frame t (rigid translation up/toward the body).

        PlanError when the hand and face limits leave less than ``min_lift`` (m) of lift.
        """
        pos, rot = self.obj_pos[t], self.obj_rot[t]
        lift = float(self.rng.uniform(*height_range))
        grasp_z = self._max_grasp_z
        lift = min(lift, hand_max - grasp_z)
        top = float((self.obj.vertices @ rot.T)[:, 2].max() + pos[2])
        lift = min(lift, TOP_MAX - top)  # keep tall objects (lamps) below the face
        if lift < min_lift:
            raise PlanError(f"the object can be lifted only {lift:.2f} m (< {min_lift}) below the face")
        lift = max(lift, 0.06)
        pull = float(self.rng.uniform(*toward))
        fwd = np.array([np.cos(self.yaw[t]), np.sin(self.yaw[t]), 0.0])
        vb = _to_body(self.obj.vertices @ rot.T + pos, self.root_xy[t], self.yaw[t])
        near = float(vb[:, 0].min())
        pull = min(pull, max(near - 0.2, 0.0)) if pull > 0 else pull
        if clear_legs:
            # the thighs swing forward when walking: keep the object above the knees or ahead of them
            bottom = float(vb[:, 2].min()) + lift
            knee_z = 0.55 * self.limbs.standing_height / 0.95
            if bottom < knee_z:
                pull = min(pull, near - 0.4)  # negative: move it away from the body
        return pos + np.array([0, 0, lift]) - pull * fwd, rot.copy()

    def move_object(self, t0, t1, pos1, rot1=None, *, hold_after=True, arc_height=0.0):
        """Min-jerk object motion from its pose at t0 to (pos1, rot1) at t1."""
        p0, R0 = self.obj_pos[t0].copy(), self.obj_rot[t0].copy()
        R1 = R0 if rot1 is None else rot1
        n = t1 - t0
        u = min_jerk(np.linspace(0, 1, n + 1))
        pos = p0 + (pos1 - p0) * u[:, None]
        if arc_height:
            pos[:, 2] += arc_height * np.sin(np.pi * np.linspace(0, 1, n + 1))
        self.obj_pos[t0:t1 + 1] = pos
        from genhoi_core.data.motion import _slerp

        self.obj_rot[t0:t1 + 1] = _slerp(np.broadcast_to(R0, (n + 1, 3, 3)), np.broadcast_to(R1, (n + 1, 3, 3)), u)
        if hold_after:
            self.obj_pos[t1:] = pos[-1]
            self.obj_rot[t1:] = self.obj_rot[t1]

    def finalize_fingers(self, grasps, contact):
        """Re-aim each hand's fingers along the average arm direction over its whole contact.

        Grasps are rigid in the object frame, so a finger direction chosen for the floor pose
        alone bends the wrist badly once the object is lifted; the mean (object-frame) direction
        from an estimated shoulder to the hand over the contact keeps the wrist moderate.
        Kept only if the re-aimed hand still passes the grasp validation.
        """
        out = []
        for side, g in enumerate(grasps):
            if g is None or contact[side] is None:
                out.append(g)
                continue
            c0, c1 = contact[side]
            frames = np.arange(c0, min(c1, self.T), 3)
            R, p = self.obj_rot[frames], self.obj_pos[frames]
            H = np.einsum("tij,j->ti", R, g.hand_local) + p
            sh_b = np.stack([np.full(len(frames), 0.05), np.full(len(frames), 0.19 if side == 0 else -0.19),
                             np.clip(H[:, 2] + 0.5, 0.75, 1.4)], -1)
            yaw_R = M.rot_z(self.yaw[frames])
            sh = np.concatenate([self.root_xy[frames], np.zeros((len(frames), 1))], -1) + \
                np.einsum("tij,tj->ti", yaw_R, sh_b)
            d = np.einsum("tji,tj->ti", R, M.normalize(H - sh)).mean(0)
            n = g.normal_local
            f = d - np.dot(d, n) * n
            if np.linalg.norm(f) < 0.2:
                out.append(g)
                continue
            fingers = np.stack([M.normalize(f)] * 2)
            normals = np.stack([n] * 2)
            rot_local = M.hand_rotation(self.limbs, fingers, normals)[side]
            g2 = Grasp(side=side, hand_local=g.hand_local, rot_local=rot_local, point_local=g.point_local,
                       normal_local=n)
            out.append(g2 if self.planner.valid(g2, self.obj_rot[c0], self.obj_pos[c0]) else g)
        return out

    def script(self, interaction, grasps, contact, reach):
        grasps = self.finalize_fingers(grasps, contact)
        return Script(interaction=interaction, root_xy=self.root_xy, yaw=self.yaw, walk_segments=self.walk,
                      obj_pos=self.obj_pos, obj_rot=self.obj_rot, grasps=grasps, contact=contact, reach=reach,
                      params=self.params)


def _grasp_z(b: ScriptBuilder, grasps, t):
    return max(float((b.obj_rot[t] @ g.hand_local + b.obj_pos[t])[2]) for g in grasps if g is not None)


def carry_approach(b: ScriptBuilder, rng, T: int, *, walk_percent: int):
    """The start of a two-hand carry (lift_carry, place_at_height): stand off the object, maybe walk
    in (within ``walk_percent`` of a 120-frame clip), reach, and take the object's two-hand grasp.

    Returns ``(c0, grasps, reach)``: the grasp frame, the two grasps and the reach's length (frames).
    """
    style = b.obj.grasp.two_hand
    b.setup(gap_range=(0.18, 0.3) if style == "side" else (0.22, 0.34),
            lateral_max=0.4 if style == "side" else 1.0, long_lateral=style == "top")
    reach = int(rng.integers(*REACH_FRAMES))
    t_arrive = b.walk_in(max_frames=_frames(T, walk_percent), prob=0.3, max_dist=0.8)
    c0 = t_arrive + reach + int(rng.integers(0, 4))
    grasps = b.two_hand_grasp(c0, style, b.obj.grasp.two_hand_band)
    b._max_grasp_z = _grasp_z(b, grasps, c0)
    return c0, grasps, reach


# --- execution ---------------------------------------------------------------------------------

def capsule_axis_points(limbs: M.Limbs, pose: M.PoseResult, frames, samples: int = 5):
    """World samples (F, P, S, 3) along each body capsule's axis at ``frames``, and the radii (P,)."""
    from genhoi_core import body

    drivers = body.part_drivers()
    ends = body.capsule_endpoints_rest(limbs.offsets)  # (P, 2, 3)
    rest = M.sk.rest_joints(limbs.offsets)
    s = np.linspace(0, 1, samples)
    axis = ends[:, None, 0] + s[None, :, None] * (ends[:, None, 1] - ends[:, None, 0])  # (P, S, 3) rest
    local = axis - rest[drivers][:, None]
    fr = np.asarray(frames)
    J = pose.joints[fr][:, drivers]  # (F, P, 3)
    G = pose.global_rot[fr][:, drivers]  # (F, P, 3, 3)
    return J[:, :, None] + np.einsum("fpij,psj->fpsi", G, local), body.capsule_radii()


def support_penetration(limbs: M.Limbs, pose: M.PoseResult, script: Script, obj: LibraryObject) -> tuple:
    """Deepest (body capsules, object vertices) penetration (m, >= 0) into the script's support box."""
    fr = np.arange(len(script.yaw))
    world, radii = capsule_axis_points(limbs, pose, fr)
    body_depth = float((radii[None, :, None] - script.support.signed_distance(world)).max())
    verts = np.einsum("tij,nj->tni", script.obj_rot, obj.vertices) + script.obj_pos[:, None]
    obj_depth = float(-script.support.signed_distance(verts).min())
    return max(0.0, body_depth), max(0.0, obj_depth)


def capsule_depth(limbs: M.Limbs, pose: M.PoseResult, script: Script, obj: LibraryObject, frames,
                  samples: int = 5) -> np.ndarray:
    """(F, P) depth (m, > 0 inside) of each body capsule's axis samples into the object at ``frames``."""
    fr = np.asarray(frames)
    world, radii = capsule_axis_points(limbs, pose, fr, samples)
    R = script.obj_rot[fr]
    p = script.obj_pos[fr]
    loc = np.einsum("fji,fpsj->fpsi", R, world - p[:, None, None])
    sd = _fast_sdf(obj)(loc.reshape(-1, 3)).reshape(loc.shape[:-1])
    return (radii[None, :, None] - sd).max(axis=-1)


def body_penetration(limbs: M.Limbs, pose: M.PoseResult, script: Script, obj: LibraryObject,
                     frame_stride: int = 1, samples: int = 5, return_detail: bool = False):
    """Deepest penetration (m) of the body capsules into the object (capsule axis SDF - radius).

    Returns ``(held, free)``:

    * ``held``: the non-hand capsules in frames where a hand holds the object (arms hugging
      a box touch it; the hands themselves are placed by the grasp validation);
    * ``free``: every capsule in frames where no hand holds the object, plus each hand's
      own capsule in the frames where that hand is not in contact (reaching in, letting go,
      swinging past). A body part inside a *free* object would shove it: the physics
      check (genhoi_core.simulation) then sees the object kicked away from its trajectory.

    Procedural objects use their analytic SDF; mesh objects their oriented bounding box
    shrunk by 15% (cheap and conservative enough for a rejection test). With
    ``return_detail`` also the worst (part name, frame) of each.
    """
    from genhoi_core import body

    T = len(script.yaw)
    fr = np.arange(0, T, frame_stride)
    depth = capsule_depth(limbs, pose, script, obj, fr, samples)  # (F, P)
    t = np.arange(T)
    contact = np.zeros((T, 2), bool)
    for side, interval in enumerate(script.contact):
        if interval is not None and script.grasps[side] is not None:
            contact[:, side] = (t >= interval[0]) & (t < interval[1])
    contact = contact[fr]
    held = contact.any(axis=1)
    if script.foot is not None:  # a foot driving the object holds it as a hand does (the held-body limit)
        c0, c1 = script.foot.contact
        held |= (fr >= c0) & (fr < c1)
    hand_idx = [body.part_index(name) for name in body.HAND_PARTS]
    is_hand = np.zeros(depth.shape[1], bool)
    is_hand[hand_idx] = True
    held_mask = held[:, None] & ~is_hand[None]
    free_mask = ~held[:, None] & np.ones_like(is_hand)[None]
    for side, k in enumerate(hand_idx):
        free_mask[:, k] = ~contact[:, side]

    def worst(mask):
        d = np.where(mask, depth, -np.inf)
        if not np.isfinite(d).any():
            return 0.0, None, None
        f, part = np.unravel_index(np.argmax(d), d.shape)
        return float(max(0.0, d[f, part])), body.BODY_PARTS[part].name, int(fr[f])

    h, f = worst(held_mask), worst(free_mask)
    if return_detail:
        return h, f
    return h[0], f[0]


def _fast_sdf(obj: LibraryObject):
    """Object-frame SDF for planning: analytic for procedural objects, shrunk OBB for meshes."""
    if obj.parts:
        return obj.sdf
    v = obj.vertices
    c = (v.max(0) + v.min(0)) / 2
    h = 0.85 * (v.max(0) - v.min(0)) / 2

    def box(q):
        d = np.abs(q - c) - h
        return np.linalg.norm(np.maximum(d, 0), axis=-1) + np.minimum(d.max(-1), 0)

    return box


def _obstacle(script: Script, obj: LibraryObject | None):
    if obj is None:
        return None
    sdf = _fast_sdf(obj)
    v = obj.vertices
    centre = (v.max(0) + v.min(0)) / 2
    reach = float(np.linalg.norm(v - centre, axis=1).max()) + 0.15  # farther points cannot touch

    def fn(frames, pts):
        R = script.obj_rot[frames]
        p = script.obj_pos[frames]
        loc = np.einsum("fji,fnj->fni", R, pts - p[:, None]).reshape(-1, 3)
        out = np.full(len(loc), 1.0)
        near = np.sum((loc - centre) ** 2, axis=1) < reach ** 2
        if near.any():
            out[near] = sdf(loc[near])
        return out.reshape(pts.shape[:-1])

    return fn


@dataclass
class Execution:
    pose: M.PoseResult
    feet: M.FootTracks
    contacts: np.ndarray  # (T, 4)
    hand_target: np.ndarray  # (T, 2, 3)
    in_contact: np.ndarray  # (T, 2) bool
    max_contact_error: float  # m, FK hand joint vs planned target in contact frames


def _reaim_wrists(script: Script, limbs: M.Limbs, pose: M.PoseResult, hand_rot: np.ndarray,
                  obj: LibraryObject) -> bool:
    """Second pass: point each grasping hand along its mean solved forearm direction (object frame).

    Updates ``hand_rot`` (and the script's grasps) in place where the re-aimed hand still passes
    the grasp validation; returns whether anything changed.
    """
    planner = Planner(obj, limbs)
    changed = False
    for side, g in enumerate(script.grasps):
        if g is None:
            continue
        c0, c1 = script.contact[side]
        frames = np.arange(c0, min(c1, len(script.yaw)))
        if len(frames) == 0:
            continue
        R = script.obj_rot[frames]
        fore = pose.joints[frames, 20 + side] - pose.joints[frames, 18 + side]
        d = np.einsum("tji,tj->ti", R, M.normalize(fore)).mean(0)
        n = g.normal_local
        f = d - np.dot(d, n) * n
        if np.linalg.norm(f) < 0.3:
            continue
        rot_local = M.hand_rotation(limbs, np.stack([M.normalize(f)] * 2), np.stack([n] * 2))[side]
        g2 = Grasp(side=side, hand_local=g.hand_local, rot_local=rot_local, point_local=g.point_local,
                   normal_local=n)
        if not planner.valid(g2, script.obj_rot[c0], script.obj_pos[c0]):
            continue
        script.grasps[side] = g2
        hand_rot[:, side] = script.obj_rot @ rot_local
        changed = True
    return changed


CLEARANCE = 0.015  # m; hand/forearm capsules reaching in or letting go stay this far out of the object
_CLEAR_ITERS = 4


def _clear_free_arms(script: Script, limbs: M.Limbs, obj: LibraryObject, pose: M.PoseResult, hand_pos, hand_rot,
                     weight, in_contact, locals_) -> M.PoseResult:
    """Keep reaching/releasing arms out of the object.

    Outside its contact interval a hand's target is a blend of the hanging arm and the
    grasp pre-pose (``APPROACH_OFFSET`` out along the surface normal); the straight blend
    from a hand hanging beside the thigh to a grasp on a table top cuts through the
    table's edge, and a hand inside an object that is not (or no longer) held would shove
    it. Where the solved hand or forearm capsule comes within ``CLEARANCE`` of the object
    in those frames, the pre-pose is moved further out along the normal (dilated and
    smoothed over time so the motion stays smooth) and the arms are solved again.
    ``hand_pos`` is updated in place.
    """
    from genhoi_core import body

    T = len(script.yaw)
    parts = [[body.part_index(f"{side}_hand"), body.part_index(f"{side}_forearm")] for side in ("left", "right")]
    normals = np.zeros((T, 2, 3))
    for side, g in enumerate(script.grasps):
        if g is not None:
            normals[:, side] = np.einsum("tij,j->ti", script.obj_rot, g.normal_local)
    moving = (weight > 0) & ~in_contact
    if not moving.any():
        return pose
    extra = np.zeros((T, 2))
    kernel = np.hanning(9)
    kernel /= kernel.sum()
    # Only the frames where an arm moves free can need clearing: measure just those.
    frames = np.flatnonzero(moving.any(axis=1))
    for _ in range(_CLEAR_ITERS):
        depth = np.full((T, len(body.BODY_PARTS)), -np.inf)
        depth[frames] = capsule_depth(limbs, pose, script, obj, frames)  # (F, P)
        need = np.zeros((T, 2))
        for side in (0, 1):
            d = depth[:, parts[side]].max(axis=1) + CLEARANCE
            need[:, side] = np.where(moving[:, side] & (d > 0), d / np.maximum(weight[:, side], 0.25), 0.0)
        if not need.any():
            break
        for side in (0, 1):
            grown = np.array([need[max(0, t - 3):t + 4, side].max() for t in range(T)])
            grown = np.convolve(np.pad(grown, 4, mode="edge"), kernel, mode="valid")
            extra[:, side] = np.minimum(extra[:, side] + grown * moving[:, side], 0.3)
        target = hand_pos + extra[..., None] * normals
        pose = M.solve_pose(limbs, hand_pos=target, hand_rot=hand_rot, arm_weight=weight, **locals_)
    hand_pos += extra[..., None] * normals
    return pose


def execute(script: Script, limbs: M.Limbs, rng, obj: LibraryObject | None = None, *,
            upright: bool = True) -> Execution:
    T = len(script.yaw)
    t = np.arange(T, dtype=np.float64)
    hand_pos = np.zeros((T, 2, 3))
    hand_rot = np.tile(np.eye(3), (T, 2, 1, 1))
    weight = np.zeros((T, 2))
    in_contact = np.zeros((T, 2), bool)
    A = script.reach
    for side in (0, 1):
        g = script.grasps[side]
        if g is None:
            continue
        c0, c1 = script.contact[side]
        H = np.einsum("tij,j->ti", script.obj_rot, g.hand_local) + script.obj_pos
        R = script.obj_rot @ g.rot_local
        N = np.einsum("tij,j->ti", script.obj_rot, g.normal_local)
        off = APPROACH_OFFSET * (1 - M.ramp(t, c0 - 0.55 * A, c0))
        off += APPROACH_OFFSET * M.ramp(t, c1, c1 + 0.5 * A)
        off[(t >= c0) & (t < c1)] = 0.0
        w = M.ramp(t, c0 - A, c0 - 0.35 * A) * (1 - M.ramp(t, c1 + 0.3 * A, c1 + A))
        w[(t >= c0 - 0.35 * A) & (t < c1 + 0.3 * A)] = 1.0
        hand_pos[:, side] = H + off[:, None] * N
        hand_rot[:, side] = R
        weight[:, side] = w
        in_contact[:, side] = (t >= c0) & (t < c1)
    wrist_goal = M.wrist_from_hand(limbs, hand_pos, hand_rot)
    active = weight > 0.2
    drop, bend, feasible = M.plan_posture(limbs, script.root_xy, script.yaw, wrist_goal, active,
                                          obstacle=_obstacle(script, obj), upright=upright)
    if not feasible.all():
        raise PlanError(f"no posture reaches the hand targets at {int((~feasible).sum())} frames")
    feet = M.plan_gait(limbs, script.root_xy, script.yaw, script.walk_segments, rng)
    if script.foot is not None:
        drive = script.foot
        feet.ankle[drive.active, drive.side] = drive.ankle[drive.active]
        feet.planted[drive.active, drive.side] = 0.0
    # arm swing while walking with free hands: opposite to the same-side foot
    yaw = script.yaw
    ank_b = _to_body(feet.ankle, script.root_xy[:, None], yaw[:, None])
    swing = 0.45 * (ank_b[:, ::-1, 0] - ank_b[:, :, 0])
    swing = np.clip(swing, -0.25, 0.25) * (1 - weight)
    sway = 0.0 * t
    pose = M.solve_pose(limbs, root_xy=script.root_xy, yaw=yaw, drop=drop, bend=bend, feet=feet,
                        hand_pos=hand_pos, hand_rot=hand_rot, arm_weight=weight, arm_swing=swing, pelvis_sway=sway)
    if obj is not None and _reaim_wrists(script, limbs, pose, hand_rot, obj):
        pose = M.solve_pose(limbs, root_xy=script.root_xy, yaw=yaw, drop=drop, bend=bend, feet=feet,
                            hand_pos=hand_pos, hand_rot=hand_rot, arm_weight=weight, arm_swing=swing,
                            pelvis_sway=sway)
    if obj is not None:
        pose = _clear_free_arms(script, limbs, obj, pose, hand_pos, hand_rot, weight, in_contact, locals_=dict(
            root_xy=script.root_xy, yaw=yaw, drop=drop, bend=bend, feet=feet, arm_swing=swing, pelvis_sway=sway))
    err = 0.0
    hands = pose.joints[:, [22, 23]]
    if in_contact.any():
        err = float(np.linalg.norm(hands - hand_pos, axis=-1)[in_contact].max())
    contacts = np.zeros((T, 4))
    contacts[:, 0:2] = in_contact
    contacts[:, 2:4] = feet.planted
    return Execution(pose=pose, feet=feet, contacts=contacts, hand_target=hand_pos, in_contact=in_contact,
                     max_contact_error=err)
