"""Atomic file writes: the one way skrbf writes a file.

A file is written to a temporary file in the target's directory, flushed
and fsynced, then renamed over the target with :func:`os.replace` (atomic on
POSIX and Windows). If anything fails before the rename, the temporary file
is deleted and the target is left exactly as it was: a reader sees either
the old complete file or the new complete file, never a partial one. So
writing a result over its own input (``skrbf smooth a.xyz a.xyz``) is safe.
"""

import os
import tempfile
from contextlib import contextmanager

__all__ = ["atomic_write"]

_UMASK = None


def _umask():
    """The process umask (read once: ``os.umask`` can only be read by setting it)."""
    global _UMASK
    if _UMASK is None:
        _UMASK = os.umask(0o022)
        os.umask(_UMASK)
    return _UMASK


def _fsync_directory(directory):
    """Make the rename durable (POSIX); a no-op where directories cannot be opened."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # pragma: no cover - e.g. Windows
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - file systems without directory fsync
        pass
    finally:
        os.close(fd)


@contextmanager
def atomic_write(path, mode="w", *, encoding="utf-8"):
    """Open a temporary file that replaces ``path`` when the block succeeds.

    Parameters
    ----------
    path : str or path-like
        The target. A symbolic link is followed: its target file is
        replaced, the link stays.
    mode : {"w", "wb"}, default="w"
        Text (UTF-8, ``\\n`` line ends) or binary.
    encoding : str, default="utf-8"
        Text encoding (text mode only).

    Yields
    ------
    file object
        Open on the temporary file (its name ends in ``.tmp``, so callers
        that write through a library choosing the format by suffix must
        name the format, e.g. ``savefig(f, format="png")``).

    Raises
    ------
    OSError
        When the directory does not exist or is not writable, or the write
        fails (disk full, file size limit); the target is then unchanged
        and no temporary file remains.

    Examples
    --------
    >>> import os, tempfile
    >>> from skrbf._files import atomic_write
    >>> path = os.path.join(tempfile.mkdtemp(), "out.txt")
    >>> with atomic_write(path) as f:
    ...     _ = f.write("complete\\n")
    >>> open(path).read()
    'complete\\n'
    >>> try:
    ...     with atomic_write(path) as f:
    ...         _ = f.write("part")
    ...         raise RuntimeError("failed mid-way")
    ... except RuntimeError:
    ...     pass
    >>> open(path).read(), sorted(os.listdir(os.path.dirname(path)))
    ('complete\\n', ['out.txt'])
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb'; got {mode!r}.")
    target = os.path.realpath(os.fspath(path))
    directory, name = os.path.split(target)
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{name}.", suffix=".tmp")
    if mode == "wb":
        f = os.fdopen(fd, "wb")
    else:
        f = os.fdopen(fd, "w", encoding=encoding, newline="\n")
    try:
        try:
            mode_bits = os.stat(target).st_mode & 0o7777  # keep an existing file's mode
        except FileNotFoundError:
            mode_bits = 0o666 & ~_umask()  # as open() would create it
        os.chmod(tmp, mode_bits)
        with f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        f.close()  # idempotent
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    _fsync_directory(directory)
