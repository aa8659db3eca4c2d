#!/usr/bin/env bash
# Drops (or restores) the link FROM -> TO of a running system at run time: sets the parameter
# dropped_links of /follower_TO through the standard rcl_interfaces services (with rclpy from
# tests/ros2, set up on first use). FROM = 0 is the leader.
# Usage: launch_scripts/drop_link.sh FROM TO [--restore]      (ROS_DOMAIN_ID as for the run)
# DROP_LINK_TIMEOUT (s, default 30): how long each call may wait for /follower_TO to be discovered.
# With a ROS 2 install the same is: ros2 param set /follower_TO dropped_links "[FROM]"
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
[ $# -ge 2 ] || { sed -n '2,7p' "$0" | sed 's/^# \{0,1\}//' >&2; exit 2; }
from=$1; to=$2; restore=${3:-}
[[ "$from" =~ ^[0-9]+$ && "$to" =~ ^[0-9]+$ ]] || { echo "drop_link.sh: FROM and TO must be agent numbers" >&2; exit 2; }
# the venv of tests/ros2 (set up on first use; a check of setup.sh costs seconds under load)
. "$root/tests/ros2/env.sh" 2>/dev/null || { bash "$root/tests/ros2/setup.sh" >/dev/null && . "$root/tests/ros2/env.sh"; }
node="/follower_$to"
wait=${DROP_LINK_TIMEOUT:-30}
current=$(python3 "$root/tests/ros2/peer_params.py" --node "$node" --get dropped_links --timeout "$wait" |
  python3 -c 'import json,sys; print(" ".join(str(k) for k in json.load(sys.stdin)["values"]["dropped_links"]["value"]))')
links=()
for k in $current; do [ "$k" = "$from" ] || links+=("$k"); done
[ "$restore" = "--restore" ] || links+=("$from")
value="[$(IFS=,; echo "${links[*]}")]"
exec python3 "$root/tests/ros2/peer_params.py" --node "$node" --set dropped_links "$value" --type integer_array --timeout "$wait"
