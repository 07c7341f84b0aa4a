"""Atomic, link-safe file and folder writes: every genhoi output goes through here.

A file is written to a fresh temporary name in its target folder, created with
``O_CREAT | O_EXCL | O_NOFOLLOW`` (so a planted symlink is never followed or
truncated), flushed with ``fsync`` and renamed over the target. ``rename``
replaces a symlink at the target name instead of writing through it. Modes
follow the umask (the file is created with 0666 and the kernel applies it).

A run that writes several files (``genhoi generate``) writes them into a private
staging folder beside the target folder and swaps the two in one step
(``renameat2(RENAME_EXCHANGE)`` on Linux), so the folder holds either the
previous run's files or the new run's files, never a mix.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import glob
import os
import secrets
import shutil
import signal
import socket
import sys
import tempfile
import threading
from pathlib import Path
from typing import Callable, Iterator

from genhoi_core.errors import OutputError

_TMP_SUFFIX = ".tmp"  # temporary files are hidden: ".<name>.<random>.tmp"
_STAGE_SUFFIX = ".partial"  # staging folders: ".<folder>.<host>.<pid>.<random>.partial"
_NEW_FILE_MODE = 0o666  # before the umask, as open() / touch make files
_NEW_DIR_MODE = 0o777  # before the umask, as mkdir makes folders
_CREATE_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC
_RENAME_NOREPLACE = 1  # linux/fs.h: rename, failing with EEXIST when the target exists
_RENAME_EXCHANGE = 2  # linux/fs.h: swap two paths atomically
_AT_FDCWD = -100  # linux/fcntl.h: paths relative to the working directory
_MAX_NAME_TRIES = 100  # fresh random names tried before giving up (collisions are ~never)
_MAX_NUMBERED = 9999  # highest suffix free_path tries (session_9999.mcap)


def current_umask() -> int:
    """The process umask, read from /proc without changing it (so no other thread ever sees umask 0)."""
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o077)  # fallback: briefly the strictest mask, never a looser one
    os.umask(mask)
    return mask


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return  # some file systems refuse to open folders; the rename is still atomic
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _check_target(path: Path) -> Path:
    path = Path(path)
    if not path.name:
        raise OutputError(f"output path {str(path)!r} names no file")
    if path.is_dir() and not path.is_symlink():
        raise OutputError(f"cannot write {path}: it is a directory")
    return path


def _create_temp(path: Path) -> tuple[int, Path]:
    folder = path.parent
    for _ in range(_MAX_NAME_TRIES):
        tmp = folder / f".{path.name}.{secrets.token_hex(6)}{_TMP_SUFFIX}"
        try:
            return os.open(tmp, _CREATE_FLAGS, _NEW_FILE_MODE), tmp
        except FileExistsError:
            continue
        except OSError as err:
            raise OutputError(f"cannot write {path}: {err.strerror or err}") from None
    raise OutputError(f"cannot write {path}: no free temporary name in {folder}")


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, *, overwrite: bool = True) -> Iterator:
    """A binary file object whose contents replace ``path`` when the block ends without error.

    On an exception (or a signal turned into one) the temporary file is removed
    and ``path`` keeps its previous contents. With ``overwrite=False`` an existing
    ``path`` (even one created while writing) is never replaced: OutputError.
    """
    path = _check_target(Path(path))
    fd, tmp = _create_temp(path)
    try:
        with os.fdopen(fd, "wb") as stream:
            yield stream
            stream.flush()
            os.fsync(stream.fileno())
        if overwrite:
            os.replace(tmp, path)
        else:
            _rename_noreplace(tmp, path)
    except BaseException as err:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(err, OSError) and not isinstance(err, OutputError):
            raise OutputError(f"cannot write {path}: {err.strerror or err}") from None
        raise
    _fsync_dir(path.parent)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A fresh path (in a private 0700 folder beside ``path``) for writers that need a file name.

    For libraries that open the file themselves (video encoders): nobody else can
    plant a link at the yielded name, and it is renamed over ``path`` when the
    block succeeds. The yielded name keeps the suffix of ``path``.
    """
    path = _check_target(Path(path))
    try:
        private = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=_TMP_SUFFIX, dir=path.parent))
    except OSError as err:
        raise OutputError(f"cannot write {path}: {err.strerror or err}") from None
    try:
        target = private / path.name
        yield target
        if not target.is_file():
            raise OutputError(f"cannot write {path}: the writer produced no file")
        os.chmod(target, _NEW_FILE_MODE & ~current_umask())
        os.replace(target, path)
    finally:
        shutil.rmtree(private, ignore_errors=True)
    _fsync_dir(path.parent)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_open`); returns the path."""
    with atomic_open(path) as stream:
        stream.write(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` as UTF-8 to ``path`` atomically; returns the path."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def _rename_noreplace(src: Path, dst: Path) -> None:
    if _RENAMEAT2 is not None:
        if _RENAMEAT2(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), _RENAME_NOREPLACE) == 0:
            return
        code = ctypes.get_errno()
        if code == errno.EEXIST:
            raise OutputError(f"{dst} already exists; not overwriting it")
        if code not in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
            raise OutputError(f"cannot write {dst}: {os.strerror(code)}")
    try:
        os.link(src, dst)  # fails when dst exists, never replaces it
    except FileExistsError:
        raise OutputError(f"{dst} already exists; not overwriting it") from None
    os.unlink(src)


def free_path(path: str | os.PathLike, *, always_number: bool = False) -> Path:
    """``path`` if no file or link is there, else the first free ``stem_NNN.suffix`` beside it.

    With ``always_number`` the names start at ``stem_001.suffix`` (recordings).
    Write it with ``atomic_open(..., overwrite=False)``: a name taken meanwhile
    is then refused, never overwritten.
    """
    path = Path(path)
    candidates = [] if always_number else [path]
    candidates += [path.with_name(f"{path.stem}_{n:03d}{path.suffix}") for n in range(1, _MAX_NUMBERED + 1)]
    for candidate in candidates:
        if not os.path.lexists(candidate):
            return candidate
    raise OutputError(f"no free name left for {path} (tried up to suffix {_MAX_NUMBERED})")


# --------------------------------------------------------------------------- whole folders

def _libc_renameat2():
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name, use_errno=True)
        function = libc.renameat2
    except (OSError, AttributeError, TypeError):
        return None
    function.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    return function


_RENAMEAT2 = _libc_renameat2()


def _exchange(a: Path, b: Path) -> bool:
    """Swap two existing paths atomically; False where the OS or file system cannot."""
    if _RENAMEAT2 is None:
        return False
    if _RENAMEAT2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OutputError(f"cannot replace {b}: {os.strerror(code)}")


def _swap_into_place(stage: Path, out: Path) -> None:
    if not os.path.lexists(out):
        try:
            os.rename(stage, out)
            return
        except OSError as err:
            if err.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                raise OutputError(f"cannot create {out}: {err.strerror or err}") from None
    if _exchange(stage, out):
        _remove_old(stage)  # now the previous run's files
        return
    # fallback (no renameat2): a short window where ``out`` is missing, never mixed
    old = out.with_name(f".{out.name}.{secrets.token_hex(6)}.old")
    os.rename(out, old)
    os.rename(stage, out)
    _remove_old(old)


def _remove_old(path: Path) -> None:
    """Delete what was swapped out: a folder, or a link planted at ``out`` meanwhile (never its target)."""
    if path.is_symlink() or not path.is_dir():
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
    else:
        shutil.rmtree(path, ignore_errors=True)


def check_output_dir(out: str | os.PathLike, *, overwrite: bool,
                     is_replaceable: Callable[[Path], bool]) -> Path:
    """Validate an output folder argument; returns it as an absolute path (links not followed).

    Raises OutputError for an empty name, the working directory (or a parent of
    it), a symlink, a file, or a non-empty folder without ``overwrite`` or one
    holding files that ``is_replaceable`` does not accept.
    """
    if not str(out).strip():
        raise OutputError("the output directory is empty; give a folder name, e.g. --out out/run1")
    path = Path(os.path.abspath(out))
    cwd = Path(os.getcwd())
    if path == cwd or path in cwd.parents:
        raise OutputError(f"refusing to use {path} (the working directory or one of its parents) as the output "
                          "directory; give a sub-folder")
    if path.is_symlink():
        raise OutputError(f"output directory {path} is a symbolic link; give the real folder")
    if path.exists():
        if not path.is_dir():
            raise OutputError(f"output directory {path} exists and is not a directory")
        if not os.access(path, os.W_OK | os.X_OK):
            raise OutputError(f"cannot write to output directory {path}: permission denied")
        if any(path.iterdir()):
            if not overwrite:
                raise OutputError(f"output directory {path} is not empty; pass --overwrite to replace "
                                  "the previous run there")
            if not is_replaceable(path):
                raise OutputError(f"output directory {path} holds files genhoi did not write; refusing to "
                                  "replace it even with --overwrite")
    return path


def _stage_prefix(out: Path) -> str:
    return f".{out.name}.{socket.gethostname()}."


def _remove_abandoned_stages(out: Path) -> None:
    """Delete staging folders of ``out`` left by killed runs (same host, process gone)."""
    prefix = _stage_prefix(out)
    for stage in out.parent.glob(f"{glob.escape(prefix)}*{_STAGE_SUFFIX}"):
        pid = stage.name[len(prefix):].split(".", 1)[0]
        if not pid.isdigit() or stage.is_symlink() or not stage.is_dir():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(stage, ignore_errors=True)
        except PermissionError:
            pass  # another user's live process


@contextlib.contextmanager
def staged_output_dir(out: Path) -> Iterator[Path]:
    """A private folder beside ``out`` to write a run into; it becomes ``out`` when the block succeeds.

    ``out`` is then replaced as a whole (its previous files are removed). On an
    exception the staging folder is deleted and ``out`` is untouched. Validate
    ``out`` with :func:`check_output_dir` first.
    """
    out = Path(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        _remove_abandoned_stages(out)
        stage = Path(tempfile.mkdtemp(prefix=f"{_stage_prefix(out)}{os.getpid()}.", suffix=_STAGE_SUFFIX,
                                      dir=out.parent))
    except OSError as err:
        raise OutputError(f"cannot write to output directory {out}: {err.strerror or err}") from None
    try:
        yield stage
        os.chmod(stage, _NEW_DIR_MODE & ~current_umask())  # mkdtemp made it 0700 while being written
        _swap_into_place(stage, out)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    _fsync_dir(out.parent)


class TerminatedError(BaseException):
    """SIGTERM arrived; raised in the main thread so that ``finally`` blocks clean up."""


_SIGTERM_EXIT = 128 + signal.SIGTERM  # the shell's status for "killed by SIGTERM"


@contextlib.contextmanager
def sigterm_raises(what: str = "genhoi") -> Iterator[None]:
    """Inside the block, SIGTERM unwinds the stack (so staging folders are removed) and exits 143.

    The first SIGTERM raises :class:`TerminatedError` in the main thread; later
    ones are ignored while the cleanup runs. At the end of the block the error
    becomes one line on stderr and ``SystemExit(143)``. Only in the main thread.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def _raise(signum, frame):
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise TerminatedError(f"terminated by signal {signum}")

    previous = signal.signal(signal.SIGTERM, _raise)
    try:
        yield
    except TerminatedError:
        print(f"{what}: terminated (SIGTERM); nothing of this run was kept", file=sys.stderr)
        raise SystemExit(_SIGTERM_EXIT) from None
    finally:
        signal.signal(signal.SIGTERM, previous)
