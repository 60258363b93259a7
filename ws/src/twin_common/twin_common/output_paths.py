"""Output paths checked before any work: one line naming the argument, never a traceback.

Pure: no rclpy. A run that writes its results at the end (an experiment, a sweep, a
recorded launch) checks its output location first, so a directory it cannot create or write
(a parent that is a file, a read-only file system, no permission) fails in a second with
the argument's name instead of after minutes with an ``OSError``.
"""

import os
from pathlib import Path
import tempfile


class OutputPathError(ValueError):
    """An output path that cannot be created or written."""


def writable_dir(path: str | Path, argument: str, create: bool = True) -> Path:
    """``path`` as a directory this process can write (created with its parents if
    ``create``).

    Raises
    ------
    OutputPathError
        Naming ``argument``: a parent or ``path`` itself is a file, it cannot be created,
        or a file cannot be written in it.
    """
    path = Path(path)
    for ancestor in (path, *path.parents):
        if ancestor.exists():
            if not ancestor.is_dir():
                raise OutputPathError(f'{argument} {path}: {ancestor} is a file, not a directory')
            break
    try:
        if create:
            path.mkdir(parents=True, exist_ok=True)
        elif not path.exists():
            raise OutputPathError(f'{argument} {path}: no such directory')
        if not path.is_dir():
            raise OutputPathError(f'{argument} {path}: not a directory')
        handle, probe = tempfile.mkstemp(prefix='.twin-write-check-', dir=path)
        os.close(handle)
        os.unlink(probe)
    except OSError as exc:
        where = f' ({exc.filename})' if exc.filename and str(exc.filename) != str(path) else ''
        raise OutputPathError(
            f'{argument} {path}: cannot write there: {exc.strerror or exc}{where}'
        ) from None
    return path


def writable_parent(path: str | Path, argument: str) -> Path:
    """``path`` (a file or directory to be made) whose parent directory is writable
    (created if missing); ``path`` itself is not created."""
    path = Path(path)
    for ancestor in path.parents:
        if ancestor.exists():
            if not ancestor.is_dir():
                raise OutputPathError(f'{argument} {path}: {ancestor} is a file, not a directory')
            break
    writable_dir(path.parent, argument)
    return path
