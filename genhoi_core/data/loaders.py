"""Public motion / HOI formats -> genhoi types, without SMPL model files.

Two layouts are read (see docs/formats.md for the field tables):

* **AMASS** ``.npz`` human motion (``trans``, ``poses`` or ``root_orient`` +
  ``pose_body``, ``mocap_framerate``/``mocap_frame_rate``, ``betas``, ``gender``):
  :func:`load_amass_motion` -> :class:`HumanMotion`, or :func:`load_amass` ->
  an :class:`HOISequence` without an object.
* **OMOMO / CHOIS** processed sequences (``seq_name``, ``trans``,
  ``root_orient``, ``pose_body``, ``betas``, ``gender``, ``obj_trans``,
  ``obj_rot``, ``obj_scale``, optional ``obj_com_pos``, ``rest_offsets``,
  ``trans2joint``), one ``.npz`` per sequence: :func:`load_omomo_sequence`,
  :func:`iter_omomo_sequences`. CHOIS ships them as a joblib pickle; genhoi never
  unpickles, so convert once with the snippet in docs/formats.md.

Frames and axes
---------------
Both datasets store SMPL(-H/-X) parameters in a **z-up world**: the model's own
axes are SMPL's (x left, y up, z forward) and ``root_orient`` is the rotation
from those body axes to the world, so genhoi's world is taken to be the dataset
world unchanged (``canonicalize=True`` additionally moves the first pelvis above
the origin facing +x). genhoi's body axes are (x forward, y left, z up), related
to SMPL's by the fixed change of basis ``v_genhoi = C v_smpl`` with
:data:`SMPL_TO_GENHOI` ``C = [[0,0,1],[1,0,0],[0,1,0]]``. Hence

* local rotations of joints 1..21: ``R_genhoi = C R_smpl C^T``;
* pelvis (global) orientation: ``R_genhoi = R_root_orient C^T`` (the body stands
  upright: genhoi's up axis z maps to SMPL's y, which ``root_orient`` maps to the
  world's up);
* offsets: ``o_genhoi = C o_smpl`` (``skeleton.REST_OFFSETS`` was made that way).

The pelvis position: SMPL rotates the body about the pelvis joint ``J0``, so the
posed pelvis is ``trans + J0`` (CHOIS writes ``trans - trans2joint``). When a file
has ``trans2joint`` it is used; otherwise ``J0`` is the SMPL neutral template's
pelvis, :data:`SMPL_PELVIS_REST` (times ``height_scale``).

Approximations (no SMPL/SMPL-X model files here)
------------------------------------------------
* Joint positions come from genhoi's fixed SMPL-neutral skeleton
  (``skeleton.REST_OFFSETS``, optionally scaled by ``height_scale``), not from the
  subject's ``J_regressor`` output; OMOMO files that carry the subject's own
  ``rest_offsets`` (CHOIS does) use those instead. ``betas`` and ``gender`` are
  kept in ``metadata`` but do not change the skeleton: a beta -> height mapping
  needs the model's shape blend shapes, and a guessed linear coefficient would be
  wrong for the gendered models. Pass ``height_scale`` (e.g. subject height /
  1.70 m) when the stature matters.
* The pelvis offset ``J0`` is the neutral template's (+-2 cm across shapes).
* Hand articulation (SMPL-H/X finger joints) is dropped: genhoi's hand joints
  are fixed offsets from the wrists. The body surface is capsules (body.py).
"""

from __future__ import annotations

import json
import os
import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from genhoi_core import rotations, skeleton
from genhoi_core.errors import FileFormatError, SequenceError
from genhoi_core.sequence import HOISequence

DEFAULT_FPS = 30.0  # Hz, genhoi's working rate (reference.md §1)
OMOMO_FPS = 30.0  # Hz, rate of the OMOMO/CHOIS processed sequences

# v_genhoi = C @ v_smpl: genhoi x (forward) = SMPL z, y (left) = SMPL x, z (up) = SMPL y.
SMPL_TO_GENHOI = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
# Pelvis joint J0 of the SMPL neutral template (zero betas), SMPL model axes
# (x left, y up, z forward), metres. Approximate: SMPL-H/X and other shapes
# differ by up to ~2 cm.
SMPL_PELVIS_REST = np.array([-0.0018, -0.2233, 0.0282])
# Rx(+90 deg): a y-up world's y axis -> z, its z -> -y.
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
_NUM_BODY = skeleton.NUM_ROTATED_JOINTS - 1  # 21 body joints after the pelvis
_PICKLE_SUFFIXES = (".p", ".pkl", ".pickle", ".joblib")
_MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb")
_MAX_SOURCE_FPS = 1000.0  # Hz


@dataclass
class HumanMotion:
    """A human motion in genhoi's world frame (x forward, y left, z up, metres).

    Attributes:
        root_pos: (T, 3) pelvis position, metres.
        local_rot: (T, 22, 3, 3) local joint rotations (pelvis: world orientation).
        fps: frames per second (Hz).
        rest_offsets: (24, 3) parent-relative offsets used for FK, metres.
        metadata: JSON-serialisable extras (source file, betas, gender, source fps).
    """

    root_pos: np.ndarray
    local_rot: np.ndarray
    fps: float
    rest_offsets: np.ndarray = field(default_factory=lambda: skeleton.REST_OFFSETS.copy())
    metadata: dict = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.root_pos.shape[0])

    def joints(self) -> np.ndarray:
        """(T, 24, 3) global joint positions by FK, metres."""
        joints, _ = skeleton.forward_kinematics(self.root_pos, self.local_rot, self.rest_offsets)
        return joints

    def resampled(self, fps: float) -> "HumanMotion":
        """This motion at ``fps`` (linear root, slerp rotations); see :func:`resample_indices`."""
        i0, i1, w = resample_indices(self.num_frames, self.fps, fps)
        return HumanMotion(root_pos=_lerp(self.root_pos, i0, i1, w), local_rot=_slerp(self.local_rot, i0, i1, w),
                           fps=float(fps), rest_offsets=self.rest_offsets, metadata=dict(self.metadata))

    def to_sequence(self, *, text: str = "", metadata: dict | None = None) -> HOISequence:
        """An HOISequence with no object: the object sits at the origin with identity
        rotation, contacts are zero and ``metadata["has_object"]`` is False (exporters
        then draw no object)."""
        num_frames = self.num_frames
        meta = {**self.metadata, **(metadata or {}), "has_object": False}
        return HOISequence.from_local_rotations(
            root_pos=self.root_pos, local_rot=self.local_rot, object_pos=np.zeros((num_frames, 3)),
            object_rot=np.tile(np.eye(3), (num_frames, 1, 1)),
            contacts=np.zeros((num_frames, len(skeleton.CONTACT_NAMES))),
            rest_offsets=self.rest_offsets, fps=self.fps, text=text, metadata=meta)


# ---------------------------------------------------------------- conversions


def smpl_to_genhoi_rotations(root_orient, pose_body) -> np.ndarray:
    """SMPL axis-angle root (T, 3) + body (T, 63) -> genhoi local rotations (T, 22, 3, 3).

    ``R_pelvis = R(root_orient) C^T``, ``R_j = C R(pose_j) C^T`` (module docstring).
    """
    root = np.asarray(root_orient, np.float64).reshape(-1, 3)
    body = np.asarray(pose_body, np.float64).reshape(root.shape[0], _NUM_BODY, 3)
    c = SMPL_TO_GENHOI
    out = np.empty((root.shape[0], skeleton.NUM_ROTATED_JOINTS, 3, 3))
    out[:, 0] = rotations.axis_angle_to_matrix(root) @ c.T
    out[:, 1:] = c @ rotations.axis_angle_to_matrix(body) @ c.T
    return out


def smpl_offsets_to_genhoi(offsets_smpl, *, hands_scale: float = 1.0) -> np.ndarray:
    """(22 or 24, 3) SMPL-axes parent offsets -> genhoi (24, 3).

    With 22 rows the hand joints (22, 23) take genhoi's default wrist->hand
    offsets times ``hands_scale``.
    """
    off = np.asarray(offsets_smpl, np.float64)
    if off.ndim != 2 or off.shape[1] != 3 or off.shape[0] not in (skeleton.NUM_ROTATED_JOINTS, skeleton.NUM_JOINTS):
        raise FileFormatError(f"rest_offsets must be (22, 3) or (24, 3), got {off.shape}")
    out = skeleton.REST_OFFSETS * hands_scale
    out = out.copy()
    out[: off.shape[0]] = off @ SMPL_TO_GENHOI.T
    out[0] = 0.0  # the root offset is the translation, not part of the skeleton
    return out


def resample_indices(num_frames: int, src_fps: float, dst_fps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Source frame pairs and weights for output times ``k / dst_fps`` within the clip.

    Output frame k sits at ``t = k / dst_fps`` seconds, k = 0 .. floor((T-1) *
    dst/src); it blends source frames ``i0`` and ``i1 = i0 + 1`` with weight
    ``w`` on ``i1``. 120 frames at 120 Hz -> 30 frames at 30 Hz (every 4th frame,
    w = 0).
    """
    for name, value in (("source fps", src_fps), ("target fps", dst_fps)):
        if not (np.isfinite(value) and 0.0 < value <= _MAX_SOURCE_FPS):
            raise SequenceError(f"{name} must be in (0, {_MAX_SOURCE_FPS:g}] Hz, got {value}")
    ratio = src_fps / dst_fps
    count = int(np.floor((num_frames - 1) / ratio + 1e-9)) + 1
    pos = np.arange(count) * ratio
    i0 = np.minimum(np.floor(pos + 1e-9).astype(int), num_frames - 1)
    w = np.clip(pos - i0, 0.0, 1.0)
    w[w < 1e-9] = 0.0
    i1 = np.minimum(i0 + 1, num_frames - 1)
    return i0, i1, w


def _lerp(x, i0, i1, w):
    x = np.asarray(x, np.float64)
    shape = (-1,) + (1,) * (x.ndim - 1)
    return x[i0] * (1.0 - w.reshape(shape)) + x[i1] * w.reshape(shape)


def _slerp(rot, i0, i1, w):
    rot = np.asarray(rot, np.float64)
    weight = np.broadcast_to(w.reshape((-1,) + (1,) * (rot.ndim - 3)), (len(i0),) + rot.shape[1:-2])
    return rotations.slerp_matrix(rot[i0], rot[i1], np.array(weight))  # a writable copy for torch


def _nearest_rotation(rot: np.ndarray, what: str) -> np.ndarray:
    """Project (T, 3, 3) near-rotations onto SO(3) (SVD); refuse reflections."""
    if (np.linalg.det(rot) < 0).any():
        raise FileFormatError(f"{what} contains reflections (det < 0), not rotations")
    return rotations.nearest_rotation(rot)


def _canonicalize(root_pos, local_rot, points=(), rots=()):
    from genhoi_core.representation import CanonicalFrame

    frame = CanonicalFrame.from_pelvis(root_pos[0], local_rot[0, 0])
    local_rot = local_rot.copy()
    local_rot[:, 0] = frame.to_canonical_rotations(local_rot[:, 0])
    return (frame.to_canonical_points(root_pos), local_rot, [frame.to_canonical_points(p) for p in points],
            [frame.to_canonical_rotations(r) for r in rots])


# ---------------------------------------------------------------- npz access


class _NpzFields:
    """Lazy, pickle-free access to an .npz with precise error messages."""

    def __init__(self, path: str | os.PathLike, kind: str):
        self.path = Path(path)
        if self.path.suffix.lower() in _PICKLE_SUFFIXES:
            raise FileFormatError(f"{self.path}: genhoi does not load pickle files (they can run code); convert"
                                  f" the {kind} data to .npz first, see docs/formats.md")
        if self.path.is_dir():
            raise FileFormatError(f"{self.path} is a directory, expected a {kind} .npz file")
        if not self.path.is_file():
            raise FileFormatError(f"{self.path} does not exist")
        try:
            self._data = np.load(self.path, allow_pickle=False)
        except (zipfile.BadZipFile, ValueError, OSError, EOFError) as err:
            raise FileFormatError(f"{self.path} is not a readable .npz file: {err}") from None
        if not hasattr(self._data, "files"):
            raise FileFormatError(f"{self.path} is a single .npy array, expected an .npz archive of {kind} fields")
        self.kind = kind
        self.keys = set(self._data.files)

    def has(self, key: str) -> bool:
        return key in self.keys

    def get(self, key: str, *, required: bool = True):
        if key not in self.keys:
            if required:
                raise FileFormatError(f"{self.path}: not a {self.kind} file, it lacks '{key}'"
                                      f" (has: {', '.join(sorted(self.keys)) or 'nothing'})")
            return None
        try:
            value = self._data[key]
        except ValueError as err:  # object arrays need pickle
            if required:
                raise FileFormatError(f"{self.path}: field '{key}' is a pickled object array, which genhoi"
                                      f" refuses; store it as a numeric/string array ({err})") from None
            return None
        return value

    def array(self, key: str, shape: tuple, *, required: bool = True) -> np.ndarray | None:
        """A finite float64 array whose shape matches ``shape`` (-1 = any)."""
        value = self.get(key, required=required)
        if value is None:
            return None
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise FileFormatError(f"{self.path}: '{key}' is not numeric (dtype {value.dtype})") from None
        if arr.ndim != len(shape) or any(s not in (-1, a) for s, a in zip(shape, arr.shape)):
            want = "(" + ", ".join("T" if s == -1 else str(s) for s in shape) + ")"
            raise FileFormatError(f"{self.path}: '{key}' must have shape {want}, got {arr.shape}")
        if not np.isfinite(arr).all():
            raise FileFormatError(f"{self.path}: '{key}' contains NaN/inf values")
        return arr

    def scalar(self, *keys: str) -> float | None:
        for key in keys:
            value = self.get(key, required=False)
            if value is not None:
                try:
                    return float(np.asarray(value, dtype=np.float64).reshape(-1)[0])
                except (TypeError, ValueError, IndexError):
                    raise FileFormatError(f"{self.path}: '{key}' is not a number") from None
        return None

    def text(self, key: str) -> str | None:
        value = self.get(key, required=False)
        if value is None:
            return None
        value = np.asarray(value)
        if value.dtype.kind == "S":
            return value.reshape(-1)[0].decode("utf-8", "replace") if value.size else ""
        if value.dtype.kind == "U":
            return str(value.reshape(-1)[0]) if value.size else ""
        return None

    def close(self):
        self._data.close()


def _frames_consistent(path, arrays: dict[str, np.ndarray]) -> int:
    counts = {key: arr.shape[0] for key, arr in arrays.items() if arr is not None}
    if len(set(counts.values())) > 1:
        raise FileFormatError(f"{path}: fields disagree on the frame count: {counts}")
    num_frames = next(iter(counts.values()))
    if num_frames < 1:
        raise FileFormatError(f"{path}: has no frames")
    return num_frames


def _betas_meta(fields: _NpzFields) -> dict:
    meta = {}
    betas = fields.get("betas", required=False)
    if betas is not None:
        try:
            meta["betas"] = [float(b) for b in np.asarray(betas, np.float64).reshape(-1)]
        except (TypeError, ValueError):
            pass
    gender = fields.text("gender")
    if gender is not None:
        meta["gender"] = gender
    return meta


def _default_offsets(height_scale: float, rest_offsets) -> np.ndarray:
    if not (np.isfinite(height_scale) and 0.3 <= height_scale <= 3.0):
        raise SequenceError(f"height_scale must be in [0.3, 3], got {height_scale}")
    if rest_offsets is not None:
        off = np.asarray(rest_offsets, np.float64)
        if off.shape != (skeleton.NUM_JOINTS, 3):
            raise SequenceError(f"rest_offsets must be (24, 3), got {off.shape}")
        return off
    return skeleton.BodyShape(height_scale=height_scale).offsets()


# ---------------------------------------------------------------- AMASS


def load_amass_motion(path: str | os.PathLike, *, fps: float | None = DEFAULT_FPS, source_fps: float | None = None,
                      height_scale: float = 1.0, rest_offsets=None, canonicalize: bool = False,
                      up_axis: str = "z") -> HumanMotion:
    """Read an AMASS ``.npz`` motion as a :class:`HumanMotion` at ``fps`` (None: keep the source rate).

    Fields: ``trans`` (T, 3); ``poses`` (T, >= 66; SMPL-H 156 or SMPL-X 165, the
    first 66 are root + 21 body joints, axis-angle) or ``root_orient`` (T, 3) +
    ``pose_body`` (T, 63); ``mocap_framerate`` or ``mocap_frame_rate`` (or pass
    ``source_fps``); optional ``betas``, ``gender`` (metadata only). Hand poses,
    DMPLs and expressions are ignored.

    AMASS worlds are z-up (``up_axis="z"``, the default). For files whose world
    is y-up (SMPL's native frame, as some re-exports use) pass ``up_axis="y"``:
    the whole motion is then turned by ``Rx(+90 deg)`` (y up -> z up).
    """
    if up_axis not in ("z", "y"):
        raise SequenceError(f"up_axis must be 'z' or 'y', got {up_axis!r}")
    fields = _NpzFields(path, "AMASS motion")
    try:
        trans = fields.array("trans", (-1, 3))
        if fields.has("root_orient") and fields.has("pose_body"):
            root_orient = fields.array("root_orient", (-1, 3))
            pose_body = fields.array("pose_body", (-1, 3 * _NUM_BODY))
        else:
            poses = fields.array("poses", (-1, -1))
            if poses.shape[1] < 3 * skeleton.NUM_ROTATED_JOINTS:
                raise FileFormatError(f"{fields.path}: 'poses' has {poses.shape[1]} values per frame;"
                                      " need at least 66 (root + 21 body joints, axis-angle)")
            root_orient, pose_body = poses[:, :3], poses[:, 3:3 * skeleton.NUM_ROTATED_JOINTS]
        _frames_consistent(fields.path, {"trans": trans, "root_orient": root_orient, "pose_body": pose_body})
        rate = source_fps if source_fps is not None else fields.scalar("mocap_framerate", "mocap_frame_rate")
        if rate is None:
            raise FileFormatError(f"{fields.path}: no 'mocap_framerate'/'mocap_frame_rate'; pass source_fps=")
        meta = {"source": "amass", "source_file": fields.path.name, "source_fps": float(rate), **_betas_meta(fields)}
    finally:
        fields.close()
    offsets = _default_offsets(height_scale, rest_offsets)
    local_rot = smpl_to_genhoi_rotations(root_orient, pose_body)
    root_pos = trans + SMPL_PELVIS_REST * height_scale
    if up_axis == "y":
        root_pos = root_pos @ Y_UP_TO_Z_UP.T
        local_rot[:, 0] = Y_UP_TO_Z_UP @ local_rot[:, 0]
        meta["up_axis"] = "y (turned to z-up)"
    if canonicalize:
        root_pos, local_rot, _, _ = _canonicalize(root_pos, local_rot)
    motion = HumanMotion(root_pos=root_pos, local_rot=local_rot, fps=float(rate), rest_offsets=offsets,
                         metadata=meta)
    if fps is not None and float(fps) != motion.fps:
        motion = motion.resampled(float(fps))
    return motion


def load_amass(path: str | os.PathLike, *, text: str = "", **kwargs) -> HOISequence:
    """:func:`load_amass_motion` as an HOISequence without an object (``has_object`` False)."""
    return load_amass_motion(path, **kwargs).to_sequence(text=text)


# ---------------------------------------------------------------- OMOMO / CHOIS


def object_name_from_seq_name(seq_name: str) -> str:
    """``"sub1_largebox_000"`` -> ``"largebox"`` (OMOMO's ``sub<k>_<object>_<index>``)."""
    parts = str(seq_name).split("_")
    if len(parts) < 3 or not re.fullmatch(r"sub\d+", parts[0]):
        raise FileFormatError(f"seq_name {seq_name!r} is not of the form sub<k>_<object>_<index>")
    return "_".join(parts[1:-1])


def find_object_mesh(object_dir: str | os.PathLike, name: str) -> Path:
    """``<dir>/<name>.<ext>`` or OMOMO's ``<dir>/<name>_cleaned_simplified.obj``."""
    folder = Path(object_dir)
    tried = [folder / f"{name}{suffix}" for suffix in _MESH_SUFFIXES]
    tried.append(folder / f"{name}_cleaned_simplified.obj")
    for candidate in tried:
        if candidate.is_file():
            return candidate
    raise FileFormatError(f"no mesh for object {name!r} in {folder} (tried {', '.join(p.name for p in tried)})")


def _side_file(folder, seq_name: str, suffix: str) -> Path | None:
    if folder is None:
        return None
    candidate = Path(folder) / f"{seq_name}{suffix}"
    return candidate if candidate.is_file() else None


def load_omomo_sequence(path: str | os.PathLike, *, object_dir: str | os.PathLike | None = None,
                        fps: float | None = DEFAULT_FPS, source_fps: float | None = None, text: str | None = None,
                        text_dir: str | os.PathLike | None = None, contacts_dir: str | os.PathLike | None = None,
                        object_name: str | None = None, use_subject_offsets: bool = True,
                        height_scale: float = 1.0, canonicalize: bool = False) -> HOISequence:
    """Read one OMOMO/CHOIS processed sequence (``.npz``) as an HOISequence.

    Used fields: ``trans``, ``root_orient``, ``pose_body`` (human, as AMASS);
    ``obj_trans`` (T, 3, 1) or (T, 3), ``obj_rot`` (T, 3, 3), ``obj_scale`` (T,) with
    world vertices ``= obj_scale * obj_rot @ v + obj_trans`` for the raw mesh
    vertices ``v``; ``seq_name`` (object name and side files); optional
    ``rest_offsets`` (22/24, 3, SMPL axes; used when ``use_subject_offsets``),
    ``trans2joint`` (3,), ``obj_com_pos`` (T, 3), ``betas``, ``gender``,
    ``contacts`` (T, 4), ``text``, ``fps``.

    Object: its name comes from ``seq_name`` (``sub1_largebox_000`` ->
    ``largebox``; the file stem when the field is absent) unless ``object_name``
    is given. With ``object_dir`` the mesh ``<object>.obj`` (or OMOMO's
    ``<object>_cleaned_simplified.obj``) is loaded, scaled by the mean
    ``obj_scale`` and centred at its centroid (genhoi's canonical frame);
    ``object_pos`` is that centroid in the world. Without a mesh the object
    position is ``obj_com_pos`` when present, else ``obj_trans`` (the raw mesh
    origin), and ``object_mesh`` is None.

    Text: ``text`` argument, else the file's ``text``, else
    ``<text_dir>/<seq_name>.json`` (OMOMO annotations: ``{seq_name: text}``).
    Contacts: the file's ``contacts``, else ``<contacts_dir>/<seq_name>.npy``
    (CHOIS's T x 4 left hand, right hand, left foot, right foot), else zeros
    (``metadata["contacts_source"] == "none"``).
    """
    fields = _NpzFields(path, "OMOMO sequence")
    try:
        seq_name = fields.text("seq_name") or fields.path.stem
        trans = fields.array("trans", (-1, 3))
        root_orient = fields.array("root_orient", (-1, 3))
        pose_body = fields.array("pose_body", (-1, 3 * _NUM_BODY))
        obj_trans = fields.get("obj_trans")
        obj_trans = fields.array("obj_trans", (-1, 3, 1) if np.ndim(obj_trans) == 3 else (-1, 3))
        obj_trans = obj_trans.reshape(-1, 3)
        obj_rot = fields.array("obj_rot", (-1, 3, 3))
        obj_scale = fields.get("obj_scale")
        try:
            obj_scale = np.asarray(obj_scale, np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise FileFormatError(f"{fields.path}: 'obj_scale' is not numeric") from None
        obj_com = fields.array("obj_com_pos", (-1, 3), required=False)
        subject_offsets = fields.array("rest_offsets", (-1, 3), required=False) if use_subject_offsets else None
        trans2joint = fields.array("trans2joint", (-1,), required=False)
        contacts = fields.array("contacts", (-1, len(skeleton.CONTACT_NAMES)), required=False)
        file_text = fields.text("text")
        rate = source_fps if source_fps is not None else fields.scalar("fps", "mocap_frame_rate")
        meta = {"source": "omomo", "source_file": fields.path.name, "seq_name": seq_name, **_betas_meta(fields)}
    finally:
        fields.close()
    num_frames = _frames_consistent(fields.path, {"trans": trans, "root_orient": root_orient,
                                                  "pose_body": pose_body, "obj_trans": obj_trans,
                                                  "obj_rot": obj_rot, "obj_com_pos": obj_com})
    if obj_scale.size == 1:
        obj_scale = np.full(num_frames, float(obj_scale[0]))
    if obj_scale.shape[0] != num_frames or not np.isfinite(obj_scale).all() or (obj_scale <= 0).any():
        raise FileFormatError(f"{fields.path}: 'obj_scale' must be {num_frames} positive values or one")
    rate = OMOMO_FPS if rate is None else rate
    meta["source_fps"] = float(rate)
    if object_name is None:
        try:
            object_name = object_name_from_seq_name(seq_name)
        except FileFormatError:
            if object_dir is not None:
                raise FileFormatError(f"{fields.path}: cannot tell the object from seq_name {seq_name!r}"
                                      " (expected sub<k>_<object>_<index>); pass object_name=") from None
            object_name = ""
    meta["object_name"] = object_name

    # Human.
    if subject_offsets is not None:
        offsets = smpl_offsets_to_genhoi(subject_offsets, hands_scale=height_scale)
        meta["skeleton"] = "subject rest_offsets"
    else:
        offsets = _default_offsets(height_scale, None)
        meta["skeleton"] = "smpl neutral" + (f" x {height_scale:g}" if height_scale != 1.0 else "")
    if trans2joint is not None:
        if trans2joint.shape != (3,):
            raise FileFormatError(f"{fields.path}: 'trans2joint' must have 3 values, got {trans2joint.shape}")
        root_pos = trans - trans2joint
    else:
        root_pos = trans + SMPL_PELVIS_REST * height_scale
    local_rot = smpl_to_genhoi_rotations(root_orient, pose_body)

    # Object.
    obj_rot = _nearest_rotation(obj_rot, f"{fields.path}: 'obj_rot'")
    mesh = None
    if object_dir is not None:
        from genhoi_core.geometry.mesh import ObjectMesh

        mean_scale = float(obj_scale.mean())
        raw = ObjectMesh.load(find_object_mesh(object_dir, object_name), name=object_name, scale=mean_scale)
        mesh, centroid = raw.canonicalised()
        # world = s_t R_t v + t_t = (s_t / s) R_t (canonical + centroid) + t_t
        object_pos = np.einsum("tij,j->ti", obj_rot, centroid) * (obj_scale / mean_scale)[:, None] + obj_trans
        meta["obj_scale_mean"] = mean_scale
        meta["obj_scale_range"] = [float(obj_scale.min()), float(obj_scale.max())]
    else:
        object_pos = obj_com if obj_com is not None else obj_trans
        meta["object_position"] = "obj_com_pos" if obj_com is not None else "obj_trans (mesh origin)"

    # Contacts and text.
    if contacts is not None:
        meta["contacts_source"] = "file"
    else:
        side = _side_file(contacts_dir, seq_name, ".npy")
        if side is not None:
            try:
                contacts = np.asarray(np.load(side, allow_pickle=False), np.float64)
            except (ValueError, OSError) as err:
                raise FileFormatError(f"{side}: unreadable contact labels: {err}") from None
            if contacts.shape != (num_frames, len(skeleton.CONTACT_NAMES)):
                raise FileFormatError(f"{side}: contacts must be ({num_frames}, 4), got {contacts.shape}")
            meta["contacts_source"] = side.name
        else:
            contacts = np.zeros((num_frames, len(skeleton.CONTACT_NAMES)))
            meta["contacts_source"] = "none"
    contacts = np.clip(contacts, 0.0, 1.0)
    if text is None:
        text = file_text
    if text is None:
        side = _side_file(text_dir, seq_name, ".json")
        if side is not None:
            try:
                text = str(json.loads(side.read_text()).get(seq_name, ""))
            except (ValueError, AttributeError, OSError) as err:
                raise FileFormatError(f"{side}: unreadable text annotation: {err}") from None
    text = text or ""

    if canonicalize:
        root_pos, local_rot, (object_pos,), (obj_rot,) = _canonicalize(root_pos, local_rot, [object_pos], [obj_rot])
    if fps is not None and float(fps) != float(rate):
        i0, i1, w = resample_indices(num_frames, float(rate), float(fps))
        root_pos, local_rot = _lerp(root_pos, i0, i1, w), _slerp(local_rot, i0, i1, w)
        object_pos, obj_rot = _lerp(object_pos, i0, i1, w), _slerp(obj_rot, i0, i1, w)
        contacts = _lerp(contacts, i0, i1, w)
        rate = float(fps)
    return HOISequence.from_local_rotations(
        root_pos=root_pos, local_rot=local_rot, object_pos=object_pos, object_rot=obj_rot, contacts=contacts,
        rest_offsets=offsets, fps=float(rate), text=text, object_mesh=mesh,
        object_mesh_uri=mesh.source_uri if mesh is not None else "",
        object_mesh_sha256=mesh.sha256 if mesh is not None else "", metadata=meta)


def iter_omomo_sequences(folder: str | os.PathLike, **kwargs) -> Iterator[HOISequence]:
    """:func:`load_omomo_sequence` for every ``*.npz`` in ``folder`` (sorted by name)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileFormatError(f"{folder} is not a directory of OMOMO .npz sequences")
    for path in sorted(folder.glob("*.npz")):
        yield load_omomo_sequence(path, **kwargs)


__all__ = [
    "DEFAULT_FPS", "HumanMotion", "OMOMO_FPS", "SMPL_PELVIS_REST", "SMPL_TO_GENHOI", "Y_UP_TO_Z_UP",
    "find_object_mesh",
    "iter_omomo_sequences", "load_amass", "load_amass_motion", "load_omomo_sequence", "object_name_from_seq_name",
    "resample_indices", "smpl_offsets_to_genhoi", "smpl_to_genhoi_rotations",
]
