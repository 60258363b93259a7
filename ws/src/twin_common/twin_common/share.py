"""Installed data files: ``share/<package>/...`` through the ament index.

Config and data are found in the install space with
``ament_index_python.get_package_share_directory``, never by climbing from ``__file__``,
so a plain ``colcon build`` works as well as ``--symlink-install``. Pure: no rclpy.
"""

from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

from twin_common.params_file import ParamsError


def share_path(package: str, *parts: str) -> Path:
    """Path of ``share/<package>/<parts...>`` in the install space (it need not exist).

    Raises
    ------
    ParamsError
        ``package`` is not in the ament index (the install space is not sourced).
    """
    try:
        base = get_package_share_directory(package)
    except PackageNotFoundError:
        raise ParamsError(
            f'package {package!r} is not installed: build ws/ with colcon and '
            'source ws/install/setup.bash'
        ) from None
    return Path(base, *parts)


def share_file(package: str, *parts: str) -> Path:
    """Like :func:`share_path`, for a file that must exist (:class:`ParamsError` if not)."""
    path = share_path(package, *parts)
    if not path.is_file():
        raise ParamsError(f'{package}: no installed file {"/".join(parts)} ({path})')
    return path
