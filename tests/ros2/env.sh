# Source this (bash) after tests/ros2/setup.sh has run:
#
#   . tests/ros2/env.sh
#   python3 -c "import rclpy; from mas_msgs.msg import AgentState"
#
# It puts the ROS 2 Kilted venv made by setup.sh (rclpy on Fast DDS) and the
# mas_msgs interface package built from msgs/ in front of PATH, PYTHONPATH,
# LD_LIBRARY_PATH and AMENT_PREFIX_PATH, and pins DDS to loopback.
# Same venv location rule as setup.sh: $MAS_ROS2_VENV, else
# ~/.cache/mas-consensus/ros2-venv. Sourcing it twice is harmless.

MAS_ROS2_VENV="${MAS_ROS2_VENV:-$HOME/.cache/mas-consensus/ros2-venv}"
MAS_MSGS_INSTALL="$MAS_ROS2_VENV/mas_msgs_install"
export MAS_ROS2_VENV MAS_MSGS_INSTALL

if [ ! -x "$MAS_ROS2_VENV/bin/python3" ] || [ ! -f "$MAS_MSGS_INSTALL/.mas_msgs.stamp" ]; then
    echo "tests/ros2/env.sh: no ROS 2 venv with mas_msgs at $MAS_ROS2_VENV; run tests/ros2/setup.sh first" >&2
    return 1 2>/dev/null || exit 1
fi

# _mas_prepend VAR DIR: put DIR first in the colon list VAR, once.
_mas_prepend() {
    eval "_mas_cur=\${$1:-}"
    case ":$_mas_cur:" in
        *":$2:"*) ;;
        *) if [ -n "$_mas_cur" ]; then eval "export $1=\"\$2:\$_mas_cur\""; else eval "export $1=\"\$2\""; fi ;;
    esac
    unset _mas_cur
}

# Libraries the wheels vendor (auditwheel's <dist>.libs dirs: tinyxml2,
# spdlog, ...). The wheels' own .pth bootstrapper would add them by
# re-executing python; setting them here and _ROS_WHEELS_BOOTSTRAP_COMPLETE
# skips that re-exec.
for _mas_d in "$MAS_ROS2_VENV"/lib/python3.11/site-packages/*.libs; do
    [ -d "$_mas_d" ] && _mas_prepend LD_LIBRARY_PATH "$_mas_d"
done
unset _mas_d
_mas_prepend LD_LIBRARY_PATH "$MAS_ROS2_VENV/lib"
_mas_prepend LD_LIBRARY_PATH "$MAS_MSGS_INSTALL/lib"
export _ROS_WHEELS_BOOTSTRAP_COMPLETE=1

_mas_prepend PATH "$MAS_ROS2_VENV/bin"
_mas_prepend PYTHONPATH "$MAS_MSGS_INSTALL/lib/python3.11/site-packages"
# ament_index: rosidl finds its type supports, rclpy its RMW and message
# packages through these prefixes.
_mas_prepend AMENT_PREFIX_PATH "$MAS_ROS2_VENV"
_mas_prepend AMENT_PREFIX_PATH "$MAS_MSGS_INSTALL"
_mas_prepend CMAKE_PREFIX_PATH "$MAS_ROS2_VENV"
_mas_prepend CMAKE_PREFIX_PATH "$MAS_MSGS_INSTALL"
unset -f _mas_prepend

export ROS_VERSION=2
export ROS_PYTHON_VERSION=3
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
# ROS_DISTRO is left unset on purpose: ros2-client 0.12 (built for jazzy)
# logs an ERROR when ROS_DISTRO=kilted, although its wire format is the same.

# DDS stays on this host, like the project's Rust nodes (whose default is
# LOCALHOST too). With LOCALHOST, rmw_fastrtps joins no multicast and sends
# SPDP by unicast to the well-known localhost ports 7410+250*domain+2*id
# (ids 0..31), where RustDDS listens; the profile below binds Fast DDS's
# UDPv4 to 127.0.0.1 only (else it listens on 0.0.0.0 and announces every
# interface's address), plus shared memory between Fast DDS processes.
# Export other values before sourcing to override.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
MAS_FASTDDS_PROFILE="$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")" 2>/dev/null && pwd)/fastdds_localhost.xml"
if [ -f "$MAS_FASTDDS_PROFILE" ]; then
    export FASTDDS_DEFAULT_PROFILES_FILE="${FASTDDS_DEFAULT_PROFILES_FILE:-$MAS_FASTDDS_PROFILE}"
else
    echo "tests/ros2/env.sh: $MAS_FASTDDS_PROFILE not found (source env.sh with bash, by its path)" >&2
fi
unset MAS_FASTDDS_PROFILE
