"""The DDS environment of every process the twin starts: loopback only, one domain per run.

Pure: no rclpy. :func:`dds_env` is the environment of a child process (and, through
:func:`use_dds_env`, of this one, before its first ``rclpy.init``): Fast DDS reads the
profile ``share/twin_common/fastdds_loopback.xml`` (shared memory plus UDPv4 bound to
127.0.0.1, unicast discovery on loopback) and the ROS discovery range is ``SYSTEM_DEFAULT``,
so that rmw_fastrtps keeps the profile's transports (with ``LOCALHOST`` it adds a UDP
transport of its own, bound to every interface). ``TWIN_DDS_PROFILE`` names another profile
(a graph spread over several hosts needs one); Fast DDS 2.14 of the Jazzy wheels reads the
profile from ``FASTRTPS_DEFAULT_PROFILES_FILE``.
"""

from collections.abc import Mapping
import os

from twin_common.share import share_file

PROFILE_ENV = 'FASTRTPS_DEFAULT_PROFILES_FILE'
USER_PROFILE_ENV = 'TWIN_DDS_PROFILE'
DISCOVERY_RANGE = 'SYSTEM_DEFAULT'
RMW = 'rmw_fastrtps_cpp'


def profile_path(env: Mapping[str, str] | None = None) -> str:
    """The Fast DDS profile file the twin's processes use."""
    env = os.environ if env is None else env
    return env.get(USER_PROFILE_ENV) or str(share_file('twin_common', 'fastdds_loopback.xml'))


def dds_env(base: Mapping[str, str] | None = None, domain: int | None = None) -> dict[str, str]:
    """``base`` (default ``os.environ``) with the twin's DDS settings and, if given, the
    ROS domain id."""
    env = dict(os.environ if base is None else base)
    env[PROFILE_ENV] = profile_path(env)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = DISCOVERY_RANGE
    env.setdefault('RMW_IMPLEMENTATION', RMW)
    if domain is not None:
        env['ROS_DOMAIN_ID'] = str(domain)
    return env


def use_dds_env(domain: int | None = None) -> None:
    """Apply :func:`dds_env` to this process (before its first DDS participant: Fast DDS
    reads the profile once per process)."""
    os.environ.update(dds_env(os.environ, domain))
