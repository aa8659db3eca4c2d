#!/usr/bin/env bash
# Several "hosts" on one machine: network namespaces PREFIX-h1 .. PREFIX-hN, each with one
# interface eth0 (10.77.S.i/24) on a bridge in PREFIX-sw, multicast routed to it, so DDS
# discovery (SPDP multicast) and traffic cross real interfaces. Needs root and iproute2.
#
# Usage: tests/netns/hosts.sh up PREFIX N [SUBNET]   (SUBNET: third octet, default 77)
#        tests/netns/hosts.sh down PREFIX
#        tests/netns/hosts.sh loss PREFIX HOST PERCENT   drop PERCENT % of HOST's outgoing UDP
#        tests/netns/hosts.sh shape PREFIX HOST RATE     rate-limit HOST's eth0 (tbf), e.g. 20mbit
#        tests/netns/hosts.sh netem PREFIX HOST ARGS...  tc netem on HOST's eth0 (if the kernel has it)
# Run a program on a host with: ip netns exec PREFIX-h2 env ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET ...
set -euo pipefail
usage() { sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; }
[ $# -ge 2 ] || { usage >&2; exit 2; }
cmd=$1 p=$2
[[ "$p" =~ ^[a-z][a-z0-9]{0,7}$ ]] || { echo "hosts.sh: PREFIX: expected 1-8 lowercase letters/digits, got '$p'" >&2; exit 2; }
case "$cmd" in
  up)
    n=${3:?hosts.sh up PREFIX N}; net=${4:-77}
    [[ "$n" =~ ^[1-9]$ ]] || { echo "hosts.sh: N: expected 1..9, got '$n'" >&2; exit 2; }
    ip netns add "$p-sw"
    ip -n "$p-sw" link add br0 type bridge
    ip -n "$p-sw" link set br0 up
    ip -n "$p-sw" link set lo up
    for i in $(seq 1 "$n"); do
      h="$p-h$i"
      ip netns add "$h"
      ip link add "${p}h${i}" type veth peer name "${p}b${i}"
      ip link set "${p}h${i}" netns "$h"
      ip link set "${p}b${i}" netns "$p-sw"
      ip -n "$h" link set "${p}h${i}" name eth0
      ip -n "$h" addr add "10.$net.0.$i/24" dev eth0
      ip -n "$h" link set eth0 up multicast on
      ip -n "$h" link set lo up
      ip -n "$h" route add 224.0.0.0/4 dev eth0
      ip -n "$p-sw" link set "${p}b${i}" master br0
      ip -n "$p-sw" link set "${p}b${i}" up
    done
    ;;
  down)
    for ns in $(ip netns list | awk '{print $1}' | grep -E "^$p-(sw|h[0-9])$" || true); do
      ip netns pids "$ns" 2>/dev/null | xargs -r kill -KILL 2>/dev/null || true
      ip netns del "$ns"
    done
    ;;
  loss)
    h=${3:?HOST}; pct=${4:?PERCENT}
    [[ "$pct" =~ ^[0-9]{1,2}$ ]] || { echo "hosts.sh: PERCENT: expected 0..99, got '$pct'" >&2; exit 2; }
    ip netns exec "$p-h$h" nft add table inet mas
    ip netns exec "$p-h$h" nft add chain inet mas out '{ type filter hook output priority 0; }'
    ip netns exec "$p-h$h" nft add rule inet mas out oifname eth0 meta l4proto udp numgen random mod 100 '<' "$pct" counter drop
    ;;
  shape)
    h=${3:?HOST}; rate=${4:?RATE}
    ip -n "$p-h$h" link set eth0 txqueuelen 1000
    tc -n "$p-h$h" qdisc add dev eth0 root tbf rate "$rate" burst 64kbit latency 50ms
    ;;
  netem)
    h=${3:?HOST}; shift 3
    tc -n "$p-h$h" qdisc add dev eth0 root netem "$@"
    ;;
  *) usage >&2; exit 2 ;;
esac
