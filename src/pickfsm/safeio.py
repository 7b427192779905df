"""Files the user names: inputs read as regular files of bounded size, outputs checked
before the work starts and written atomically.

Inputs (`read_input`): only regular files (a FIFO, a device or a folder would
block, never end or make no sense), at most `MAX_INPUT_BYTES`, opened
non-blocking so a file swapped for a FIFO after the check cannot hang us.

Outputs (`check_output`, then `write_atomic`): never one of the run's inputs,
in a folder that exists and can be written, not read-only. An existing regular
file is replaced atomically (a temporary file beside it, then `os.replace`), so
a crash or a full disk leaves the old file or the new one, never half of
either; the replaced file keeps its permission bits, and a symlink is
followed, so its target is updated and the link stays. Something that is not
a regular file (`/dev/stdout`, `/dev/null`, a FIFO) is written in place, as
Unix tools do.

Every problem is a `FileProblem` whose message is one line naming the file.
"""

from __future__ import annotations

import errno
import os
import stat
import tempfile
from collections.abc import Iterable
from pathlib import Path

MAX_INPUT_BYTES = 4 * 1024 * 1024  # mission and cell files are a few kB


class FileProblem(ValueError):
    """A file that cannot be used as asked; the message is one line."""


def describe_os_error(exc: OSError) -> str:
    """`exc` as a short phrase (`No space left on device`), without the errno prefix."""
    if exc.errno == errno.ENOSPC:
        return "no space left on the device"
    return exc.strerror or str(exc) or type(exc).__name__


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def read_input(path: str | Path, *, max_bytes: int = MAX_INPUT_BYTES) -> bytes:
    """The bytes of the regular file `path`, refused if it is anything else or too big."""
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise FileProblem(f"{path}: no such file") from None
    except OSError as exc:  # ELOOP (a symlink loop), EACCES, ENAMETOOLONG, ...
        raise FileProblem(f"{path}: cannot read: {describe_os_error(exc)}") from None
    except ValueError:  # a NUL byte in the name
        raise FileProblem(f"{path}: not a usable file name") from None
    if not stat.S_ISREG(st.st_mode):
        raise FileProblem(f"{path}: {_kind(st.st_mode)}, not a regular file")
    if st.st_size > max_bytes:
        raise FileProblem(f"{path}: {st.st_size / 2**20:.1f} MiB; files over {max_bytes / 2**20:.0f} MiB are refused")
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as exc:
        raise FileProblem(f"{path}: cannot read: {describe_os_error(exc)}") from None
    with os.fdopen(fd, "rb") as fh:
        if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
            raise FileProblem(f"{path}: not a regular file")
        try:
            data = fh.read(max_bytes + 1)
        except OSError as exc:
            raise FileProblem(f"{path}: cannot read: {describe_os_error(exc)}") from None
    if len(data) > max_bytes:
        raise FileProblem(f"{path}: over {max_bytes / 2**20:.0f} MiB; larger files are refused")
    return data


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except (OSError, ValueError):
        return os.path.realpath(a) == os.path.realpath(b)


def check_output(path: str | Path, label: str, *, inputs: Iterable[str | Path] = ()) -> Path:
    """Refuse `path` as an output named by `label` (`--trace`) before any work is done:
    it must not be an input, nor a folder, nor read-only, and its folder must exist
    and be writable. Returns the path."""
    path = Path(path)
    where = f"{label} {path}"
    if str(path) == "":
        raise FileProblem(f"{label}: an empty file name")
    for inp in inputs:
        if _same_file(path, Path(inp)):
            raise FileProblem(f"{where}: is an input of this run ({inp}); choose another file")
    try:
        st = os.stat(path)
    except FileNotFoundError:
        st = None
    except (OSError, ValueError) as exc:
        reason = describe_os_error(exc) if isinstance(exc, OSError) else "not a usable file name"
        raise FileProblem(f"{where}: cannot be written: {reason}") from None
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            raise FileProblem(f"{where}: is a folder; give a file name")
        if not stat.S_ISREG(st.st_mode):
            return path  # /dev/stdout, a FIFO: written in place
        if not st.st_mode & 0o222 or not os.access(path, os.W_OK):
            raise FileProblem(f"{where}: the file is read-only")
    folder = Path(os.path.realpath(path)).parent
    if not folder.is_dir():
        raise FileProblem(f"{where}: the folder {path.parent} does not exist")
    if not writable_folder(folder):
        raise FileProblem(f"{where}: the folder {path.parent} is not writable")
    return path


def writable_folder(folder: Path) -> bool:
    """Whether files may be made in `folder`."""
    # The mode bits too: root may write anywhere, but a folder made read-only means "leave it".
    try:
        return bool(os.stat(folder).st_mode & 0o222) and os.access(folder, os.W_OK | os.X_OK)
    except OSError:
        return False


def _new_file_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def write_atomic(path: str | Path, data: bytes | str, *, refuse_read_only: bool = True) -> None:
    """Write `data` to `path` as a whole: the old content or the new, never a mix.

    Follows a symlink to its target; keeps an existing file's permission bits;
    refuses a read-only file. Raises FileProblem (read-only) or OSError (no space,
    no permission) with nothing left behind."""
    blob = data.encode("utf-8") if isinstance(data, str) else data
    target = Path(os.path.realpath(path))
    try:
        st = os.stat(target)
    except FileNotFoundError:
        st = None
    if st is not None and not stat.S_ISREG(st.st_mode):
        if stat.S_ISDIR(st.st_mode):
            raise FileProblem(f"{path}: is a folder")
        with open(target, "wb") as fh:  # a device or a FIFO: in place
            fh.write(blob)
        return
    if st is not None and refuse_read_only and not st.st_mode & 0o222:
        raise FileProblem(f"{path}: the file is read-only; not changed")
    if not writable_folder(target.parent):
        raise FileProblem(f"{path}: the folder {target.parent} is not writable; not changed")
    mode = stat.S_IMODE(st.st_mode) if st is not None else _new_file_mode()
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(blob)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
