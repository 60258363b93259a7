"""Write output files atomically: a temporary file beside the target, then a rename.

A failed or interrupted write leaves the previous file (or none) in place, never a half
written one; pure, no rclpy.
"""

from collections.abc import Callable, Mapping
import json
import os
from pathlib import Path
import tempfile
from typing import Any

from twin_common.params_file import ParamsError


def atomic_write(path: str | Path, write: Callable[[Path], None], parents: bool = False) -> Path:
    """Call ``write(tmp)`` for a temporary file in ``path``'s directory, then rename it.

    ``parents`` creates a missing output directory first.

    Raises
    ------
    ParamsError
        The output directory does not exist (and ``parents`` is false).
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path('.')
    if parents:
        directory.mkdir(parents=True, exist_ok=True)
    if not directory.is_dir():
        raise ParamsError(f'{path}: output directory {directory} does not exist')
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.stem}.', suffix=f'.tmp{path.suffix}', dir=directory)
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_json_atomic(
    path: str | Path,
    payload: Mapping[str, Any],
    indent: int = 1,
    parents: bool = False,
    default: Any = None,
) -> Path:
    """``payload`` as JSON (one trailing newline) to ``path``, atomically; ``default`` as in
    ``json.dump`` (e.g. ``float`` for numpy scalars)."""

    def write(tmp: Path) -> None:
        with tmp.open('w') as handle:
            json.dump(payload, handle, indent=indent, default=default)
            handle.write('\n')
            handle.flush()
            os.fsync(handle.fileno())

    return atomic_write(path, write, parents)
