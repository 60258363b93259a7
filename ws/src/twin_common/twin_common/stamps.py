"""Sim time as integer nanoseconds: the one conversion between stamps and seconds. Pure.

Every tick time is ``t_k = k Ts`` counted in integer nanoseconds; a stamp is the pair
``(sec, nanosec)`` of ``builtin_interfaces/Time``; seconds are ``ns / 10^9`` in one
division, so the nodes and the in-process runner see bitwise identical times.
"""

import numpy as np

NS_PER_S = 1_000_000_000


def join_ns(sec, nanosec):
    """``sec * 10^9 + nanosec`` (ints or int arrays) [ns]."""
    if isinstance(sec, np.ndarray) or isinstance(nanosec, np.ndarray):
        return np.asarray(sec, dtype=np.int64) * NS_PER_S + np.asarray(nanosec, dtype=np.int64)
    return int(sec) * NS_PER_S + int(nanosec)


def split_ns(ns: int) -> tuple[int, int]:
    """``ns`` -> ``(sec, nanosec)`` with ``0 <= nanosec < 10^9``."""
    return divmod(int(ns), NS_PER_S)


def seconds(ns):
    """``ns / 10^9`` [s] (float or float array)."""
    return ns / 1e9


def to_ns(t_s: float) -> int:
    """A time [s] rounded to integer nanoseconds."""
    return round(t_s * NS_PER_S)
