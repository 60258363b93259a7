"""Sim time as integer nanoseconds: the one conversion between stamps and seconds. Pure.

Every tick time is ``t_k = k Ts`` counted in integer nanoseconds; a stamp is the pair
``(sec, nanosec)`` of ``builtin_interfaces/Time``; seconds are ``ns / 10^9`` in one
division, so the nodes and the in-process runner see bitwise identical times.
"""

NS_PER_S = 1_000_000_000


def seconds(ns):
    """``ns / 10^9`` [s] (float or float array)."""
    return ns / 1e9


def to_ns(t_s: float) -> int:
    """A time [s] rounded to integer nanoseconds."""
    return round(t_s * NS_PER_S)
