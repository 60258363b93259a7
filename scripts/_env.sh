# Sourced by the entry points: venv, the colcon install space, and ROS isolation defaults.
# shellcheck shell=bash
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
source "$root/.venv/bin/activate"
# colcon's setup scripts read unset variables; relax nounset while sourcing them.
set +u
# shellcheck disable=SC1091
source "$root/ws/install/setup.bash"
set -u
# Every process the project starts uses DDS on loopback only: the Fast DDS profile of
# twin_common (shared memory + UDPv4 bound to 127.0.0.1; TWIN_DDS_PROFILE names another),
# with the discovery range SYSTEM_DEFAULT so rmw_fastrtps keeps the profile's transports
# (twin_common/dds.py does the same for the processes the twin starts).
export ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
export FASTRTPS_DEFAULT_PROFILES_FILE="${TWIN_DDS_PROFILE:-$root/ws/install/twin_common/share/twin_common/fastdds_loopback.xml}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
export TWIN_ROOT="$root"
export MPLBACKEND=Agg
