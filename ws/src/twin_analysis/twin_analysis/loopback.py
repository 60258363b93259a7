"""Servers of ours (the view page, the Foxglove bridge) bind to loopback only: they show the
lab's data to anyone who can connect. Pure."""

import ipaddress


class LoopbackError(ValueError):
    """A bind address that is not on loopback."""


def check_loopback(host: str) -> None:
    """Raise :class:`LoopbackError` unless ``host`` is a loopback address (or localhost)."""
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = host == 'localhost'
    if not loopback:
        raise LoopbackError(f'host: expected a loopback address (127.0.0.1), found {host!r}')
