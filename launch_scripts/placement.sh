# Where a node runs; sourced by launch.sh and bench.sh, with pin=1 (pin) or pin=0 (--no-pin).
# Pinned: the plant on the first core this shell may use, follower j on core j of them (round
# robin), so that a node's DDS threads and its loop hand samples over on one core; the recorder,
# which nobody waits for within a step, anywhere, its loop at nice 19 while it keeps up
# (recorder --nice 19). Unpinned: the kernel places every node. docs/src/benchmarks.md "Where a distributed
# step's time goes" has the measurements behind it.
cores=($(taskset -c -p $$ 2>/dev/null | sed 's/.*: //' | tr ',' '\n' |
  awk -F- '{ for (c = $1; c <= ($2 == "" ? $1 : $2); c++) print c }'))
[ "${#cores[@]}" -gt 0 ] || pin=0
# the command prefix of node K (plant 0, follower j: j)
on_core() { [ "$pin" = 1 ] && printf '%s\n' taskset -c "${cores[$(($1 % ${#cores[@]}))]}"; }
# the recorder's arguments
niced() { [ "$pin" = 1 ] && printf '%s\n' --nice 19; }
