#!/usr/bin/env bash
# Secured start-up with a forger on the domain (RustDDS patch 6, vendor/rustdds/PATCHED.md).
# usage: tests/secure_startup_study.sh MODE N [OUT]   MODE: samecn | intruder | none
# N short secured paper runs (t_end 2 s), each with a dds_forger of another CA started first
# (samecn: CN=/follower_2, intruder: CN=/intruder, none: no forger). Prints rc and any
# discovery time-out per run, and the fewest resends left per remote participant (from
# RustDDS's debug line "Resending at most N more times"; 10 = answered at once).
# Domains 60-89. Needs `cargo build --release --workspace --bins`.
set -u
root=$(cd "$(dirname "$0")/.." && pwd); cd "$root"
mode=$1; n=$2; base=${3:-$(mktemp -d)}
case $mode in samecn) o=0;; intruder) o=1;; none) o=2;; *) echo "MODE: samecn|intruder|none" >&2; exit 2;; esac
export RUST_LOG="info,rustdds::discovery::secure_discovery=debug"
for i in $(seq 1 "$n"); do
  d=$((60 + i % 10 + 10 * o)); export ROS_DOMAIN_ID=$d
  w=$base/$mode$i; rm -rf "$w"; mkdir -p "$w"
  launch_scripts/keystore.sh launch_scripts/scenarios/paper.toml "$w/ks" --domain $d >/dev/null 2>&1
  launch_scripts/keystore.sh launch_scripts/scenarios/paper.toml "$w/other" --domain $d >/dev/null 2>&1
  e=$w/other/enclaves/follower_2
  if [ "$mode" = intruder ]; then
    e=$w/other/enclaves/intruder; cp -rL "$w/other/enclaves/follower_2" "$e"
    openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$e/key.pem" 2>/dev/null
    openssl req -new -key "$e/key.pem" -subj "/CN=\/intruder" -out "$e/csr" 2>/dev/null
    openssl x509 -req -in "$e/csr" -CA "$w/other/public/ca.cert.pem" -CAkey "$w/other/private/ca.key.pem" \
      -set_serial 77 -days 30 -out "$e/cert.pem" 2>/dev/null
    sed -i 's#CN=/follower_2#CN=/intruder#' "$e/permissions.xml"
    openssl smime -sign -text -in "$e/permissions.xml" -out "$e/permissions.p7s" \
      -signer "$w/other/public/ca.cert.pem" -inkey "$w/other/private/ca.key.pem"
  fi
  fpid=
  if [ "$mode" != none ]; then
    target/release/dds_forger --enclave "$e" --seconds 20 >"$w/forger.json" 2>&1 & fpid=$!
  fi
  timeout 90 launch_scripts/launch.sh launch_scripts/scenarios/paper.toml --out "$w/run" --secure "$w/ks" \
    --set timing.t_end=2 >"$w/launch.out" 2>&1
  rc=$?
  echo "$mode $i rc=$rc $(grep -h 'discovery timed out' "$w"/run/logs/*.log 2>/dev/null | head -1 | cut -c1-160)"
  grep -h "Resending at most" "$w"/run/logs/*.log 2>/dev/null |
    grep -o "participant [0-9a-f]*. Resending at most [0-9]*" | awk '{print $2, $6}' |
    sort -k1,1 -k2n | awk '!s[$1]++ {printf "  %s fewest left %s\n", $1, $2}'
  [ -n "$fpid" ] && { kill "$fpid" 2>/dev/null; wait "$fpid" 2>/dev/null; }
done
echo "logs in $base"
