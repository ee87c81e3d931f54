"""Atomic file writes (a temporary file beside the target, renamed into place when complete),
and the memory check of a request before it is allocated."""

from __future__ import annotations

import os
import re
import tempfile
import time
from contextlib import contextmanager, suppress
from pathlib import Path


def memory() -> int:
    """This machine's physical memory, in bytes.

    Returns:
        The size, in bytes.
    """
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


class TooLarge(ValueError):
    """A request that would take more memory than this machine has (one line on the command line)."""


def said(err: OSError) -> str:
    """An OS error in one line: the file it concerns (an ``atomic_path`` temporary as the file
    it was to become) and why, without Python's "[Errno N]".

    Args:
        err: the error; one without a ``strerror`` is shown as ``str(err)``.

    Returns:
        The line, ``FILE: reason`` (the reason alone where it names no file).
    """
    if not err.strerror:
        return str(err)
    name = err.filename and re.sub(r"(^|/)\.(.+)\.[^./]+\.partial$", r"\1\2", os.fsdecode(err.filename))
    return f"{name}: {err.strerror}" if name else err.strerror


def fits(nbytes: int, what: str) -> None:
    """Refuse, in one line that names the size, ``what`` would take more memory than the machine has.

    Args:
        nbytes: the request's size, in bytes.
        what: the request, as the message names it.

    Raises:
        TooLarge: when ``nbytes`` exceeds this machine's physical memory.
    """
    if nbytes > memory():
        raise TooLarge(f"{what} would take {nbytes / 2 ** 30:,.1f} GiB, more than this machine's "
                         f"{memory() / 2 ** 30:,.1f} GiB")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


UMASK = _umask()  # read once, at import: os.umask can only be read by setting it
STALE_S = 3600  # a partial file unmodified this long is taken to be a dead writer's


def _remove_stale_partials(path: Path) -> None:
    prefix, suffix = f".{path.name}.", ".partial"
    cutoff = time.time() - STALE_S
    for entry in os.scandir(path.parent):
        name = entry.name
        # mkstemp's random part has no dots, so ".a.json.*.partial" is not taken for "a"'s
        if name.startswith(prefix) and name.endswith(suffix) and "." not in name[len(prefix):-len(suffix)]:
            with suppress(OSError):  # removed meanwhile by another writer, or not ours to remove
                if entry.is_file(follow_symlinks=False) and entry.stat(follow_symlinks=False).st_mtime < cutoff:
                    os.unlink(entry.path)


@contextmanager
def atomic_path(path: str | os.PathLike):
    """Yield a temporary path to write; on success it replaces ``path`` in one rename.

    On any error (or interruption) the temporary file is removed and ``path`` is left as it
    was, so nothing under the final name is ever half written. The file gets the usual
    permissions (0666 less the umask), not mkstemp's 0600.

    A process killed outright (SIGKILL, power loss) leaves its temporary file behind, so each
    call first removes the leftover temporary files of the same target that are not in use,
    by this rule: unmodified for over an hour (``STALE_S``, by mtime). A writer that holds its
    temporary file that long without writing to it may lose it (the rename then fails).

    Args:
        path: the file to write (not a folder); its folder is made where missing.

    Yields:
        The temporary file's path, ``.NAME.RANDOM.partial`` beside ``path``.
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{path} is a folder; give a file name inside it")
    path.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale_partials(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~UMASK)
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)


def shown(path: str | os.PathLike, root: str | os.PathLike = ".") -> str:
    """A path as printed: relative to ``root`` where it lies under it, else as given.

    Args:
        path: the path to print.
        root: the folder it is shown relative to (default: the working folder).

    Returns:
        The path, as text.
    """
    path, root = Path(path), Path(root)
    try:
        return str(path.absolute().relative_to(root.absolute()))
    except ValueError:
        return str(path)
