# SPDX-License-Identifier: Apache-2.0
"""Mesh URIs from ROS requests, resolved to files inside allowed roots only.

A goal's ``object_mesh_uri``, the generator's ``mesh_uri`` parameter and a
trajectory's ``object_mesh_uri`` come from the ROS graph, i.e. from anyone on
the network, so a URI is turned into a path under these rules
(:func:`resolve_mesh_uri`):

* accepted forms: a plain path (``/data/box.obj``, or ``box.obj`` relative to
  each root in turn), ``file:///abs/path.obj`` (host empty or ``localhost``) and
  ``package://<package>/<path>`` (that package's share directory, found through
  the ament index). Any other scheme (``http``, ``https``, ``ftp``, ``data``...)
  is refused: the nodes never fetch anything from the network;
* a ``..`` component is refused outright (before any resolution);
* the path is resolved (symlinks followed) and must then lie inside one of the
  resolved roots, so a symlink inside a root that points elsewhere is refused;
* it must be an existing regular file (no directory, FIFO or device), and its
  size is checked against ``max_bytes`` before a byte is read.

Roots are plain paths or ``package://<package>[/<sub>]``. The default
(:func:`default_mesh_roots`) is genhoi_ros's share directory, the object meshes
shipped with genhoi_core (``box.obj``...) and the user data folder
``$XDG_DATA_HOME/genhoi/meshes`` (``~/.local/share/genhoi/meshes``). For a
package share directory, the resolved targets of its top-level entries also count as
inside it: a development install (``scripts/bootstrap.sh``) links
``share/genhoi_ros/sim`` etc. to the source tree, and those links are part of
the installed package, not an escape. User roots get no such allowance.

A refusal that depends on the file system (missing, not a regular file, outside
the roots after following links, unreadable) gives one uniform message that
names only the URI as given and the roots, so a caller learns nothing about
files outside the roots (whether one exists, where a link points). Refusals of
the URI's form (scheme, ``..``) say what is wrong with it.

Every refusal raises :class:`MeshUriError`, a
:class:`genhoi_core.errors.MeshError`, so the generator reports it as
``INVALID_MESH`` with the reason. No rclpy import: only ``ament_index_python``,
and only when a ``package://`` URI is used.
"""

from __future__ import annotations

import os
from pathlib import Path, PurePosixPath
import re
import stat
from urllib.parse import unquote, urlsplit

from genhoi_core.errors import MeshError

__all__ = ["PACKAGE", "MeshUriError", "default_mesh_roots", "package_share", "resolve_mesh_uri", "resolve_roots"]

PACKAGE = "genhoi_ros"
_PACKAGE_PREFIX = f"package://{PACKAGE}"
DEFAULT_MAX_BYTES = 128 * 2**20  # bytes; the same default as ObjectMesh.load
SHIPPED_OBJECTS = Path(__file__).resolve().parents[1] / "genhoi_core" / "assets" / "objects"
_PACKAGE_NAME_RE = re.compile(r"^[a-z][a-z0-9_]*$")  # REP-144 package names


class MeshUriError(MeshError):
    """A mesh URI is refused (scheme, traversal, outside the roots, not a file, too big)."""


def package_share(package: str = PACKAGE) -> Path:
    """Return the share directory of ``package`` (ament index), or MeshUriError."""
    try:
        from ament_index_python.packages import get_package_share_directory, PackageNotFoundError
    except ImportError as err:  # pragma: no cover - ament_index_python ships with rclpy
        raise MeshUriError(f"package:// URIs need ament_index_python ({err})") from None
    if not _PACKAGE_NAME_RE.match(package):
        raise MeshUriError(f"{package!r} is not a ROS package name")
    try:
        return Path(get_package_share_directory(package))
    except (PackageNotFoundError, ValueError, LookupError):
        raise MeshUriError(f"package {package!r} is not in the ament index (AMENT_PREFIX_PATH)") from None


def user_mesh_dir() -> Path:
    """``$XDG_DATA_HOME/genhoi/meshes`` (default ``~/.local/share/genhoi/meshes``): a user's own meshes."""
    base = os.environ.get("XDG_DATA_HOME") or os.path.join(os.path.expanduser("~"), ".local", "share")
    return Path(base) / "genhoi" / "meshes"


def default_mesh_roots() -> list[str]:
    """Roots used when the ``mesh_roots`` parameter is left at its default (see the module docstring)."""
    return [_PACKAGE_PREFIX, str(SHIPPED_OBJECTS), str(user_mesh_dir())]


def _split_package(text: str) -> tuple[str, str] | None:
    """``(package, rest)`` of a ``package://package/rest`` string, else None."""
    if not text.startswith("package://"):
        return None
    package, _, rest = text[len("package://"):].partition("/")
    return package, rest


def _relative_parts(text: str, what: str) -> tuple[str, ...]:
    parts = PurePosixPath(text).parts
    if ".." in parts:
        raise MeshUriError(f"{what} {text!r} contains a '..' component; paths must not climb out of a root")
    return parts


def _root_dirs(root: str) -> list[Path]:
    """Return the resolved directories that count as inside ``root``."""
    package = _split_package(root)
    if package is not None:
        share = package_share(package[0])
        sub = share.joinpath(*_relative_parts(package[1].lstrip("/"), "mesh root"))
        dirs = [sub.resolve()]
        if sub == share and share.is_dir():  # installed links (development install), see module docstring
            dirs += [entry.resolve() for entry in share.iterdir() if entry.is_symlink()]
        return dirs
    if "://" in root:
        raise MeshUriError(f"mesh root {root!r}: only plain paths and package://<package>[/...] are allowed")
    if not root:
        raise MeshUriError("an empty mesh root is not allowed")
    return [Path(os.path.expanduser(root)).resolve()]


def resolve_roots(roots) -> list[tuple[str, list[Path]]]:
    """``[(root as given, [resolved dirs])]``; roots that do not exist are kept (they match nothing)."""
    return [(str(root), _root_dirs(str(root))) for root in roots]


def _candidates(uri: str, roots: list[tuple[str, list[Path]]]) -> list[Path]:
    split = urlsplit(uri)
    scheme = split.scheme.lower()
    if scheme == "file":
        if split.netloc not in ("", "localhost"):
            raise MeshUriError(f"mesh URI {uri!r}: file:// URIs must name a local file (host '' or localhost)")
        path = unquote(split.path)
        _relative_parts(path, "mesh path")
        if not path.startswith("/"):
            raise MeshUriError(f"mesh URI {uri!r}: a file:// URI needs an absolute path")
        return [Path(path)]
    if scheme == "package":
        rel = _relative_parts(unquote(split.path).lstrip("/"), "mesh path")
        if not rel:
            raise MeshUriError(f"mesh URI {uri!r} names no file")
        return [package_share(split.netloc).joinpath(*rel)]
    if scheme and len(scheme) > 1:  # "http://", "ftp:", "data:"... (a 1-letter scheme would be a drive)
        raise MeshUriError(f"mesh URI {uri!r}: scheme {scheme!r} is not allowed; use a path, file:// or "
                           "package://<package>/... (nothing is fetched from the network)")
    parts = _relative_parts(uri, "mesh path")
    path = Path(os.path.expanduser(uri))
    if path.is_absolute():
        return [path]
    return [dirs[0].joinpath(*parts) for _, dirs in roots]


def resolve_mesh_uri(uri: str, roots, *, max_bytes: int = DEFAULT_MAX_BYTES) -> Path:
    """Return the resolved path of the mesh file ``uri`` names, checked as the module docstring says.

    Args:
        uri: the URI or path.
        roots: allowed roots (strings, see the module docstring), or the output of
            :func:`resolve_roots` (resolve once, reuse per request).
        max_bytes: files larger than this are refused before reading.

    Raises:
        MeshUriError: with the reason.
    """
    if not isinstance(uri, str) or not uri.strip():
        raise MeshUriError("no mesh URI given")
    if "\0" in uri:
        raise MeshUriError("mesh URI contains a NUL character")
    uri = uri.strip()
    resolved_roots = roots if roots and isinstance(roots[0], tuple) else resolve_roots(roots)
    if not resolved_roots:
        raise MeshUriError("no mesh roots are configured (parameter mesh_roots): mesh files are disabled")
    allowed = [d for _, dirs in resolved_roots for d in dirs]
    names = ", ".join(r for r, _ in resolved_roots)
    refused = MeshUriError(f"mesh URI {uri!r}: no readable regular file by that name inside the allowed mesh "
                           f"roots ({names}); a path outside the allowed mesh roots is refused")
    for candidate in _candidates(uri, resolved_roots):
        try:
            real = candidate.resolve(strict=True)
            if not any(real == d or real.is_relative_to(d) for d in allowed):
                raise refused  # before any further look at a file outside the roots
            info = real.stat()
        except (OSError, RuntimeError):  # missing, symlink loop, permission: the same answer as outside
            continue
        if not stat.S_ISREG(info.st_mode):
            continue
        if info.st_size > max_bytes:
            raise MeshUriError(f"mesh URI {uri!r} has {info.st_size} bytes; the limit is {max_bytes}")
        return real
    raise refused
