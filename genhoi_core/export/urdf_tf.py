# SPDX-License-Identifier: Apache-2.0
"""The TF tree of a URDF from JointState positions: what robot_state_publisher computes.

:class:`UrdfKinematics` parses a URDF's joints (``fixed``, ``revolute``,
``continuous``, ``prismatic``; origin ``xyz``/``rpy``, ``axis``) and returns, for
each joint, the transform ``parent link -> child link`` as a translation (m) and
an x, y, z, w quaternion. The ROS nodes publish these on ``/tf`` (moving joints)
and ``/tf_static`` (fixed joints), and the MCAP writer records the same, so a
genhoi stream has one TF tree whether robot_state_publisher runs or not.

No ROS import: plain numpy; names are returned as strings, messages are built by
the callers. URDF conventions: ``rpy`` is fixed-axis roll-pitch-yaw, i.e.
``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``; metres and radians.
"""

from __future__ import annotations

from dataclasses import dataclass
import xml.etree.ElementTree as ET

import numpy as np

from genhoi_core import rotations
from genhoi_core.errors import SkeletonError

_MOVING = ("revolute", "continuous", "prismatic")
_SUPPORTED = (*_MOVING, "fixed")


@dataclass(frozen=True)
class UrdfJoint:
    """One URDF joint: ``parent -> child`` at ``origin`` (then its motion about/along ``axis``)."""

    name: str
    kind: str
    parent: str
    child: str
    xyz: np.ndarray  # (3,) m
    rot: np.ndarray  # (3, 3) origin rotation (from rpy)
    axis: np.ndarray  # (3,) unit vector in the joint frame


def _floats(text: str | None, default: tuple[float, float, float]) -> np.ndarray:
    if text is None:
        return np.asarray(default, dtype=np.float64)
    values = np.asarray([float(v) for v in text.split()], dtype=np.float64)
    if values.shape != (3,) or not np.isfinite(values).all():
        raise SkeletonError(f"URDF vector {text!r} must be 3 finite numbers")
    return values


def _rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    (cr, cp, cy), (sr, sp, sy) = np.cos(rpy), np.sin(rpy)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def parse_urdf_joints(urdf_xml: str) -> list[UrdfJoint]:
    """Return the joints of a URDF document, in file order (SkeletonError on an unusable one)."""
    try:
        robot = ET.fromstring(urdf_xml)
    except ET.ParseError as err:
        raise SkeletonError(f"the URDF is not well-formed XML: {err}") from None
    joints = []
    for element in robot.iter("joint"):
        name, kind = element.get("name", ""), element.get("type", "")
        if kind not in _SUPPORTED:
            raise SkeletonError(f"URDF joint {name!r} has type {kind!r}; supported: {', '.join(_SUPPORTED)}")
        parent, child = element.find("parent"), element.find("child")
        if parent is None or child is None:
            raise SkeletonError(f"URDF joint {name!r} needs a parent and a child link")
        origin = element.find("origin")
        axis_el = element.find("axis")
        axis = _floats(None if axis_el is None else axis_el.get("xyz"), (1.0, 0.0, 0.0))
        norm = np.linalg.norm(axis)
        if kind in _MOVING and norm < 1e-9:
            raise SkeletonError(f"URDF joint {name!r} has a zero axis")
        joints.append(UrdfJoint(
            name=name, kind=kind, parent=parent.get("link", ""), child=child.get("link", ""),
            xyz=_floats(None if origin is None else origin.get("xyz"), (0.0, 0.0, 0.0)),
            rot=_rpy_matrix(_floats(None if origin is None else origin.get("rpy"), (0.0, 0.0, 0.0))),
            axis=axis / norm if norm > 0 else axis))
    return joints


class UrdfKinematics:
    """Per-joint transforms of one URDF (parsed once)."""

    def __init__(self, urdf_xml: str):
        self.joints = parse_urdf_joints(urdf_xml)
        self.moving = [j for j in self.joints if j.kind in _MOVING]
        self.fixed = [j for j in self.joints if j.kind == "fixed"]
        children = {j.child for j in self.joints}
        roots = sorted({j.parent for j in self.joints} - children)
        if len(roots) != 1:
            raise SkeletonError(f"the URDF must have one root link, found {roots or 'none'}")
        self.root = roots[0]

    @property
    def moving_names(self) -> list[str]:
        return [j.name for j in self.moving]

    def moving_transforms(self, positions, names=None) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(translations (T, M, 3), quats_xyzw (T, M, 4))`` of the moving joints (order of ``self.moving``).

        ``positions`` is ``(T, D)`` (or ``(D,)``) JointState positions; ``names``
        their joint names (default: :attr:`moving_names`). Every moving joint must
        be named (SkeletonError otherwise), extra names are ignored.
        """
        pos = np.atleast_2d(np.asarray(positions, dtype=np.float64))
        names = self.moving_names if names is None else list(names)
        if pos.shape[-1] != len(names):
            raise SkeletonError(f"{pos.shape[-1]} positions but {len(names)} joint names")
        index = {name: i for i, name in enumerate(names)}
        missing = [j.name for j in self.moving if j.name not in index]
        if missing:
            raise SkeletonError(f"no position for URDF joint(s) {', '.join(missing[:4])}")
        q = pos[:, [index[j.name] for j in self.moving]]  # (T, M)
        axes = np.stack([j.axis for j in self.moving])  # (M, 3)
        origin_rot = np.stack([j.rot for j in self.moving])  # (M, 3, 3)
        revolute = np.array([j.kind != "prismatic" for j in self.moving])
        trans = np.broadcast_to(np.stack([j.xyz for j in self.moving]), (*q.shape, 3)).copy()
        # prismatic: translate along the axis (expressed in the joint frame, after the origin rotation)
        slide = np.einsum("mij,mj->mi", origin_rot, axes)[None] * q[..., None]
        trans[:, ~revolute] += slide[:, ~revolute]
        angle = np.where(revolute[None], q, 0.0)
        motion = rotations.axis_angle_to_matrix(axes[None] * angle[..., None])  # (T, M, 3, 3)
        return trans, rotations.matrix_to_quat_xyzw(origin_rot[None] @ motion)

    def fixed_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(translations (F, 3), quats_xyzw (F, 4))`` of the fixed joints (order of ``self.fixed``)."""
        if not self.fixed:
            return np.zeros((0, 3)), np.zeros((0, 4))
        return (np.stack([j.xyz for j in self.fixed]),
                rotations.matrix_to_quat_xyzw(np.stack([j.rot for j in self.fixed])))

    def link_positions(self, positions, names=None) -> dict[str, np.ndarray]:
        """``{link: (T, 3)}`` world (root link) positions of every link origin: the chain composed."""
        trans, quats = self.moving_transforms(positions, names)
        num_frames = trans.shape[0]
        local = {}
        rot = rotations.quat_xyzw_to_matrix(quats)
        for m, joint in enumerate(self.moving):
            local[joint.child] = (joint.parent, trans[:, m], rot[:, m])
        fixed_t, fixed_q = self.fixed_transforms()
        for f, joint in enumerate(self.fixed):
            local[joint.child] = (joint.parent, np.broadcast_to(fixed_t[f], (num_frames, 3)),
                                  np.broadcast_to(rotations.quat_xyzw_to_matrix(fixed_q[f]), (num_frames, 3, 3)))
        identity = np.broadcast_to(np.eye(3), (num_frames, 3, 3))
        world: dict[str, tuple[np.ndarray, np.ndarray]] = {self.root: (np.zeros((num_frames, 3)), identity)}

        def resolve(link: str):
            if link not in world:
                parent, t, r = local[link]
                parent_t, parent_r = resolve(parent)
                world[link] = (parent_t + np.einsum("tij,tj->ti", parent_r, t), parent_r @ r)
            return world[link]

        for link in local:
            resolve(link)
        return {link: t for link, (t, _) in world.items()}
