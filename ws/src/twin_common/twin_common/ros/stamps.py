"""``builtin_interfaces/Time`` <-> integer nanoseconds (:mod:`twin_common.stamps`)."""

from builtin_interfaces.msg import Time

from twin_common.stamps import join_ns, split_ns


def time_msg(ns: int) -> Time:
    """The stamp of ``ns``."""
    sec, nanosec = split_ns(ns)
    return Time(sec=sec, nanosec=nanosec)


def stamp_ns(stamp) -> int:
    """A ``Time`` (``header.stamp``, ``Clock.clock``) in nanoseconds."""
    return join_ns(stamp.sec, stamp.nanosec)
