"""Validation of an effort command (``/effort_command``) against the plant's joints.

A command names its joints in any order, or gives no names at all (then the efforts are
in joint order). It is rejected, never partly applied, when an effort is NaN or infinite,
the number of efforts is not the number of joints, or a name is unknown or repeated.
"""

from collections.abc import Sequence
import math

import numpy as np


class CommandError(ValueError):
    """An effort command that the plant rejects; the message says expected vs. found."""


class CommandParser:
    """Maps ``(names, efforts)`` of a command to the motor torque vector in joint order."""

    def __init__(self, joint_names: Sequence[str]):
        self.joint_names = tuple(joint_names)
        self._index = {name: i for i, name in enumerate(self.joint_names)}
        self._identity = list(range(len(self.joint_names)))

    def parse(self, names: Sequence[str], efforts: Sequence[float]) -> np.ndarray:
        """Motor torque ``tau_m`` [N m], shape ``(n,)``, in joint order.

        Raises
        ------
        CommandError
            Wrong number of efforts or names, unknown or repeated name, non-finite effort.
        """
        n = len(self.joint_names)
        tau = np.array(efforts, dtype=float).reshape(-1)  # a copy: not a view of the bytes
        if tau.size != n:
            raise CommandError(f'effort: expected {n} values, found {tau.size}')
        if len(names):
            if len(names) != n:
                raise CommandError(f'name: expected {n} joint names or none, found {len(names)}')
            try:
                order = [self._index[name] for name in names]
            except KeyError as exc:
                raise CommandError(
                    f'name: unknown joint {exc.args[0]!r}, expected one of '
                    f'{", ".join(self.joint_names)}'
                ) from None
            if len(set(order)) != n:
                raise CommandError(f'name: expected distinct joint names, found {list(names)}')
            if order != self._identity:
                ordered = np.empty(n)
                ordered[order] = tau
                tau = ordered
        if not all(map(math.isfinite, tau.tolist())):  # a loop: numpy's all() costs more here
            i = int(np.flatnonzero(~np.isfinite(tau))[0])
            raise CommandError(
                f'effort: expected finite values, found {float(tau[i])!r} for '
                f'{self.joint_names[i]}'
            )
        return tau
