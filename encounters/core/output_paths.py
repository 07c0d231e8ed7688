"""Output paths checked before any work, and files written atomically.

Used by every command that writes: run, render, batch, report, check, rehearse.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from encounters.core.errors import OutputError


def check_output_file(path: Path, flag: str) -> None:
    """Fail (:class:`OutputError`, exit 2) unless ``path`` can be written as a regular file.

    Checked before any work: ``path`` is not a directory or other non-regular file (a device
    such as /dev/null is refused, since the file is replaced atomically), its parent directory
    exists and a file can be created in it (probed with a temporary file, removed at once:
    permission bits alone do not tell, e.g. for root or in /proc). ``flag`` names the option
    in the message (``--junit``).
    """
    if path.is_dir():
        raise OutputError(f"{flag} {path}: is a directory; give the path of a file to write")
    if path.exists() and not path.is_file():
        raise OutputError(f"{flag} {path}: exists and is not a regular file")
    parent = path.parent
    if not parent.exists():
        raise OutputError(f"{flag} {path}: directory {parent} does not exist")
    if not parent.is_dir():
        raise OutputError(f"{flag} {path}: {parent} is not a directory")
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=parent)
    except OSError as exc:
        raise OutputError(f"{flag} {path}: cannot write in {parent}: "
                          f"{exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(probe)


def write_file_atomic(path: Path, data: bytes, flag: str) -> None:
    """Write ``data`` to ``path`` through a temporary file in its directory and a rename."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the umask applies
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
    except OSError as exc:
        raise OutputError(f"{flag} {path}: cannot write: {exc.strerror or exc}") from None


def check_output_dir(out_dir: Path, flag: str = "--out") -> None:
    """Fail early (before any simulation) if ``out_dir`` cannot be created or written.

    Every component of the path must be a directory (or be missing, below the last one that
    exists); a dangling symbolic link, a link loop or a file on the way is refused. The last
    existing directory is probed by making and removing an empty temporary directory in it,
    since permission bits do not tell (root, read-only mounts, /proc). Nothing is left behind.
    """
    existing = Path(".")
    for part in [*reversed(out_dir.parents), out_dir]:
        try:
            os.stat(part)
        except FileNotFoundError:
            if os.path.islink(part):
                raise OutputError(f"{flag} {out_dir}: {part} is a symbolic link to nothing") from None
            break
        except OSError as exc:
            raise OutputError(f"{flag} {out_dir}: {part}: {exc.strerror or exc}") from None
        except ValueError as exc:
            raise OutputError(f"{flag} {out_dir}: {exc}") from None
        if not part.is_dir():
            if part == out_dir:
                raise OutputError(f"{flag} {out_dir}: exists and is not a directory")
            raise OutputError(f"{flag} {out_dir}: {part} is not a directory, so it cannot be created")
        existing = part
    if not os.access(existing, os.W_OK | os.X_OK):
        raise OutputError(f"{flag} {out_dir}: {existing} is not writable")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".visafe-probe-", dir=existing))
    except OSError as exc:
        raise OutputError(f"{flag} {out_dir}: cannot create a directory in {existing} "
                          f"({exc.strerror or exc})") from None
