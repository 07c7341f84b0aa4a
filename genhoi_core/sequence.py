"""HOISequence: the one representation of a 4D human-object interaction.

Everything in genhoi produces or consumes this type: the data generator, both
networks, the metrics, the MuJoCo check, the ROS conversions and the exporters.
Arrays are float32 numpy, world frame (x forward, y left, z up), metres, and
``fps`` is in Hz.
"""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from genhoi_core import rotations, skeleton
from genhoi_core.errors import FileFormatError, SequenceError
from genhoi_core.fileio import atomic_open

FORMAT_VERSION = 1  # bump when the .npz layout changes; load() refuses other versions
MIN_FPS = 1.0  # Hz; below it a 4 s window would ask the simulator for hours of steps
MAX_FPS = 240.0  # Hz; above it is a unit mistake (motion capture tops out at 240 Hz)
MAX_FRAMES = 36_000  # frames per sequence (20 min at 30 Hz, 2.5 min at 240 Hz), checked before reading arrays
MAX_NPZ_BYTES = 512 * 2**20  # bytes, total decompressed size of a sequence .npz, checked from the zip directory
_MAX_HEADER_BYTES = 2**20  # bytes, the JSON header member (text + metadata)
_ORTHONORMAL_TOL = 1e-2  # max |R^T R - I| entry accepted for object rotations
_MAX_TEXT_CHARS = 2000  # longer descriptions are refused rather than silently cut

_ARRAY_SHAPES = {
    "joints": (skeleton.NUM_JOINTS, 3),
    "local_rot6d": (skeleton.NUM_ROTATED_JOINTS, 6),
    "root_pos": (3,),
    "object_pos": (3,),
    "object_rot": (3, 3),
    "contacts": (len(skeleton.CONTACT_NAMES),),
}


def check_fps(fps) -> float:
    """``fps`` as a float in [MIN_FPS, MAX_FPS] Hz, else SequenceError naming the range."""
    if isinstance(fps, (bool, np.bool_)):
        raise SequenceError(f"fps must be a number, got {fps!r}")
    try:
        value = float(fps)
    except (TypeError, ValueError):
        raise SequenceError(f"fps must be a number, got {fps!r}") from None
    if not np.isfinite(value) or not MIN_FPS <= value <= MAX_FPS:
        raise SequenceError(f"fps must be in [{MIN_FPS:g}, {MAX_FPS:g}] Hz, got {fps!r}")
    return value


def check_num_frames(num_frames: int) -> int:
    """``num_frames`` if within [1, MAX_FRAMES], else SequenceError naming the limit (call before allocating)."""
    if num_frames < 1:
        raise SequenceError("a sequence needs at least one frame")
    if num_frames > MAX_FRAMES:
        raise SequenceError(f"the sequence has {num_frames} frames, over the limit of {MAX_FRAMES}")
    return int(num_frames)


@dataclass
class HOISequence:
    """A human motion, an object trajectory and per-frame contact labels.

    Attributes:
        joints: (T, 24, 3) global joint positions, metres.
        local_rot6d: (T, 22, 6) local joint rotations in 6D (see rotations.py).
        root_pos: (T, 3) pelvis position, metres.
        object_pos: (T, 3) object origin (canonical-mesh centroid), metres.
        object_rot: (T, 3, 3) object orientation, canonical -> world.
        contacts: (T, 4) contact probability of left/right hand, left/right foot.
        fps: frames per second (Hz).
        text: the command that describes the interaction.
        object_mesh: the canonical object mesh, when known (ObjectMesh).
        object_mesh_uri / object_mesh_sha256: where the mesh came from.
        rest_offsets: (24, 3) body proportions used for FK, metres.
        metadata: JSON-serialisable extras (seed, keyframes, timings...).
    """

    joints: np.ndarray
    local_rot6d: np.ndarray
    root_pos: np.ndarray
    object_pos: np.ndarray
    object_rot: np.ndarray
    contacts: np.ndarray
    fps: float = 30.0
    text: str = ""
    object_mesh: object | None = None
    object_mesh_uri: str = ""
    object_mesh_sha256: str = ""
    rest_offsets: np.ndarray = field(default_factory=lambda: skeleton.REST_OFFSETS.copy())
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        self.fps = check_fps(self.fps)
        if hasattr(self.joints, "__len__"):  # limits first, before any array is converted or copied
            check_num_frames(len(self.joints))
        for name, trailing in _ARRAY_SHAPES.items():
            setattr(self, name, self._checked_array(name, getattr(self, name), trailing))
        num_frames = self.joints.shape[0]
        for name in _ARRAY_SHAPES:
            if getattr(self, name).shape[0] != num_frames:
                raise SequenceError(
                    f"{name} has {getattr(self, name).shape[0]} frames but joints has {num_frames}")
        check_num_frames(num_frames)
        if not isinstance(self.text, str):
            raise SequenceError(f"text must be a str, got {type(self.text).__name__}")
        if len(self.text) > _MAX_TEXT_CHARS:
            raise SequenceError(f"text has {len(self.text)} characters; the limit is {_MAX_TEXT_CHARS}")
        if self.contacts.min() < 0.0 or self.contacts.max() > 1.0:
            raise SequenceError("contacts must be probabilities in [0, 1], got range "
                                f"[{self.contacts.min():.3g}, {self.contacts.max():.3g}]")
        gram = np.einsum("tji,tjk->tik", self.object_rot, self.object_rot)
        worst = float(np.abs(gram - np.eye(3, dtype=np.float32)).max())
        if worst > _ORTHONORMAL_TOL or (np.linalg.det(self.object_rot) <= 0).any():
            raise SequenceError(f"object_rot must be proper rotation matrices (max |R^T R - I| = {worst:.3g})")
        self.rest_offsets = self._checked_array("rest_offsets", self.rest_offsets[None], (skeleton.NUM_JOINTS, 3))[0]

    @staticmethod
    def _checked_array(name, value, trailing):
        try:
            array = np.asarray(value, dtype=np.float32)
        except (TypeError, ValueError) as err:
            raise SequenceError(f"{name} is not numeric: {err}") from None
        if array.ndim != len(trailing) + 1 or array.shape[1:] != trailing:
            expected = "(T, " + ", ".join(map(str, trailing)) + ")"
            raise SequenceError(f"{name} must have shape {expected}, got {array.shape}")
        bad = ~np.isfinite(array)
        if bad.any():
            frames = np.unique(np.nonzero(bad)[0])
            raise SequenceError(f"{name} has {int(bad.sum())} NaN/inf values (first at frame {frames[0]})")
        return array

    # -- accessors ---------------------------------------------------------

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[0])

    @property
    def duration_s(self) -> float:
        return self.num_frames / self.fps

    def local_rot_matrices(self) -> np.ndarray:
        """(T, 22, 3, 3) local rotation matrices."""
        return rotations.rot6d_to_matrix(self.local_rot6d)

    def object_quat_xyzw(self) -> np.ndarray:
        """(T, 4) object orientation quaternions, x,y,z,w."""
        return rotations.matrix_to_quat_xyzw(self.object_rot)

    def hand_positions(self) -> np.ndarray:
        """(T, 2, 3) left and right hand joint positions."""
        return self.joints[:, [skeleton.LEFT_HAND, skeleton.RIGHT_HAND]]

    def object_points_world(self, local_points: np.ndarray) -> np.ndarray:
        """Map (N, 3) canonical object points to (T, N, 3) world positions."""
        return np.einsum("tij,nj->tni", self.object_rot, local_points) + self.object_pos[:, None]

    def sliced(self, start: int, stop: int) -> "HOISequence":
        """Frames [start, stop) as a new sequence sharing the object and metadata."""
        return replace(self, **{name: getattr(self, name)[start:stop] for name in _ARRAY_SHAPES},
                       metadata=dict(self.metadata))

    # -- construction helpers ----------------------------------------------

    @classmethod
    def from_local_rotations(cls, *, root_pos, local_rot, object_pos, object_rot, contacts,
                             rest_offsets=None, **kwargs) -> "HOISequence":
        """Build a sequence whose joints come from FK of (T, 22, 3, 3) local rotations."""
        offsets = skeleton.REST_OFFSETS if rest_offsets is None else np.asarray(rest_offsets)
        root_arr, rot_arr = np.asarray(root_pos), np.asarray(local_rot)
        if root_arr.ndim != 2 or root_arr.shape[1:] != (3,) or rot_arr.ndim != 4 \
                or rot_arr.shape[1:] != (skeleton.NUM_ROTATED_JOINTS, 3, 3) or rot_arr.shape[0] != root_arr.shape[0]:
            raise SequenceError(f"from_local_rotations needs root_pos of shape (T, 3) and local_rot of shape "
                                f"(T, {skeleton.NUM_ROTATED_JOINTS}, 3, 3) with the same T, got {root_arr.shape} "
                                f"and {rot_arr.shape}")
        joints, _ = skeleton.forward_kinematics(np.asarray(root_pos, np.float64),
                                                np.asarray(local_rot, np.float64), offsets)
        return cls(joints=joints, local_rot6d=rotations.matrix_to_rot6d(np.asarray(local_rot, np.float64)),
                   root_pos=root_pos, object_pos=object_pos, object_rot=object_rot, contacts=contacts,
                   rest_offsets=offsets, **kwargs)

    # -- files ---------------------------------------------------------------

    def save_npz(self, path: str | os.PathLike) -> Path:
        """Write a compressed .npz (format version FORMAT_VERSION); returns the path."""
        path = Path(path)
        arrays = {name: getattr(self, name) for name in _ARRAY_SHAPES}
        arrays["rest_offsets"] = self.rest_offsets
        if self.object_mesh is not None:
            arrays["object_vertices"] = np.asarray(self.object_mesh.vertices, np.float64)
            arrays["object_faces"] = np.asarray(self.object_mesh.faces, np.int64)
        header = {"format_version": FORMAT_VERSION, "fps": self.fps, "text": self.text,
                  "object_mesh_uri": self.object_mesh_uri, "object_mesh_sha256": self.object_mesh_sha256,
                  "object_name": getattr(self.object_mesh, "name", ""), "joint_names": list(skeleton.JOINT_NAMES),
                  "contact_names": list(skeleton.CONTACT_NAMES), "metadata": self.metadata}
        with atomic_open(path) as stream:
            np.savez_compressed(stream, header=np.array(json.dumps(header)), **arrays)
        return path

    @classmethod
    def load_npz(cls, path: str | os.PathLike) -> "HOISequence":
        """Read a file written by :meth:`save_npz`, refusing other format versions."""
        path = Path(path)
        if path.is_dir():
            raise FileFormatError(f"{path} is a directory, expected a .npz sequence file")
        if not path.is_file():
            raise FileFormatError(f"{path} does not exist")
        header, contents = _read_limited_npz(path)
        missing = [name for name in _ARRAY_SHAPES if name not in contents]
        if missing:
            raise FileFormatError(f"{path} lacks arrays {missing}")
        mesh = None
        if "object_vertices" in contents or "object_faces" in contents:
            from genhoi_core.geometry.mesh import ObjectMesh

            mesh = ObjectMesh.from_arrays(contents.get("object_vertices"), contents.get("object_faces"),
                                          name=str(header.get("object_name", "")))
        metadata = header.get("metadata", {})
        if not isinstance(metadata, dict):
            raise FileFormatError(f"{path}: header field 'metadata' must be a JSON object")
        return cls(**{name: contents[name] for name in _ARRAY_SHAPES}, fps=header["fps"], text=header["text"],
                   object_mesh=mesh, object_mesh_uri=header.get("object_mesh_uri", ""),
                   object_mesh_sha256=header.get("object_mesh_sha256", ""),
                   rest_offsets=contents.get("rest_offsets", skeleton.REST_OFFSETS),
                   metadata=metadata)


# What reading a corrupt or truncated .npz can raise (NotImplementedError: zipfile's answer to a
# member whose compression-method field is corrupt).
_ZIP_READ_ERRORS = (zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, ValueError, OSError, EOFError,
                    NotImplementedError)


def _npy_shape(archive: zipfile.ZipFile, info: zipfile.ZipInfo, path: Path) -> tuple:
    """Shape of one .npy member from its header alone (no array data is read)."""
    try:
        with archive.open(info) as member:
            version = np.lib.format.read_magic(member)
            if version == (1, 0):
                shape, _, dtype = np.lib.format.read_array_header_1_0(member)
            else:
                shape, _, dtype = np.lib.format.read_array_header_2_0(member)
    except _ZIP_READ_ERRORS as err:
        raise FileFormatError(f"{path}: member {info.filename} is not a .npy array: {err}") from None
    if dtype.hasobject:
        raise FileFormatError(f"{path}: member {info.filename} holds Python objects; refused (no pickle)")
    return shape


def _check_inflated_size(path, infos) -> None:
    total = sum(info.file_size for info in infos)
    if total > MAX_NPZ_BYTES:
        raise FileFormatError(f"{path}: decompresses to {total} bytes, over the limit of {MAX_NPZ_BYTES}")


def check_npz_size(path: str | os.PathLike) -> None:
    """FileFormatError when an .npz would decompress to more than MAX_NPZ_BYTES (from the zip directory).

    For readers of other .npz layouts (AMASS motions) that call ``np.load`` themselves.
    """
    try:
        with zipfile.ZipFile(path) as archive:
            _check_inflated_size(path, archive.infolist())
    except _ZIP_READ_ERRORS as err:
        if isinstance(err, FileFormatError):
            raise
        raise FileFormatError(f"{path} is not a readable .npz file (truncated or corrupt?): {err}") from None


def _read_limited_npz(path: Path) -> tuple[dict, dict]:
    """(header, arrays) of a sequence .npz, refusing oversized content before it is decompressed.

    Checks, in order, from the zip directory and the .npy headers: total
    decompressed size <= MAX_NPZ_BYTES; the JSON header (<= 1 MiB) with a format
    version, fps in [MIN_FPS, MAX_FPS] and a text; every array <= MAX_FRAMES rows.
    """
    try:
        with zipfile.ZipFile(path) as archive:
            infos = {info.filename.removesuffix(".npy"): info for info in archive.infolist()}
            _check_inflated_size(path, infos.values())
            if "header" not in infos:
                raise FileFormatError(f"{path} has no genhoi header; is it an HOI sequence file?")
            header = _parse_header(archive, infos["header"], path)
            for name, info in infos.items():
                shape = _npy_shape(archive, info, path)
                if shape and shape[0] > MAX_FRAMES and name in _ARRAY_SHAPES:
                    raise SequenceError(f"{path}: {name} has {shape[0]} frames, over the limit of {MAX_FRAMES}")
            with np.load(path, allow_pickle=False) as data:
                contents = {key: data[key] for key in data.files if key != "header"}
    except (*_ZIP_READ_ERRORS, KeyError) as err:
        if isinstance(err, (FileFormatError, SequenceError)):
            raise
        raise FileFormatError(f"{path} is not a readable .npz file (truncated or corrupt?): {err}") from None
    return header, contents


def _parse_header(archive: zipfile.ZipFile, info: zipfile.ZipInfo, path: Path) -> dict:
    if info.file_size > _MAX_HEADER_BYTES:
        raise FileFormatError(f"{path}: header is {info.file_size} bytes, over the limit of {_MAX_HEADER_BYTES}")
    with archive.open(info) as member:
        raw = np.lib.format.read_array(member, allow_pickle=False)
    try:
        header = json.loads(str(raw))
    except ValueError as err:
        raise FileFormatError(f"{path} has a corrupt genhoi header (not JSON: {err})") from None
    if not isinstance(header, dict):
        raise FileFormatError(f"{path} has a corrupt genhoi header (a JSON {type(header).__name__}, "
                              "expected an object)")
    version = header.get("format_version")
    if version != FORMAT_VERSION:
        raise FileFormatError(f"{path} has format version {version}; this genhoi reads version {FORMAT_VERSION}")
    for key in ("fps", "text"):
        if key not in header:
            raise FileFormatError(f"{path}: header lacks the field {key!r}")
    if not isinstance(header["text"], str):
        raise FileFormatError(f"{path}: header field 'text' must be a string")
    check_fps(header["fps"])
    return header
