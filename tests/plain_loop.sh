#!/usr/bin/env bash
# usage: tests/plain_loop.sh N: N plain lockstep paper runs in a row (domains 90-99), each
# with a 120 s limit; prints rc and wall time (RustDDS patch 7: a deadlock stopped about 1 in 10).
set -u
root=$(cd "$(dirname "$0")/.." && pwd); cd "$root"
base=$(mktemp -d)
for i in $(seq 1 "$1"); do
  export ROS_DOMAIN_ID=$((90 + i % 10))
  s=$(date +%s.%N)
  timeout 120 launch_scripts/launch.sh launch_scripts/scenarios/paper.toml --out "$base/$i" >"$base/$i.out" 2>&1
  rc=$?
  echo "$i rc=$rc $(python3 -c "print(round($(date +%s.%N)-$s,1))")s"
done
echo "logs in $base"
