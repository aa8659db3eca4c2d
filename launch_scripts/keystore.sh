#!/usr/bin/env bash
# Makes (or updates) a DDS Security keystore for a scenario, in SROS2's layout, with openssl:
#   DIR/public/{ca,identity_ca,permissions_ca}.cert.pem   the CA certificate (one CA, both roles)
#   DIR/private/{ca,identity_ca,permissions_ca}.key.pem   its private key
#   DIR/enclaves/governance.{xml,p7s}                     the domain's rules, signed by the CA
#   DIR/enclaves/<node>/ cert.pem key.pem identity_ca.cert.pem permissions_ca.cert.pem
#                        governance.p7s permissions.xml permissions.p7s
# for every node of a run (recorder, leader, follower_1..N, plant). Each node's permissions are
# least privilege, derived from the scenario's graph (`mas policy`). An existing DIR keeps its CA
# and its nodes' keys; the documents are written and signed again.
#
# Usage: launch_scripts/keystore.sh SCENARIO DIR [--domain ID] [--encrypt] [--days N]
#                                   [--set KEY=VALUE ...]
#   --domain ID  the DDS domain allowed (default $ROS_DOMAIN_ID, else 0)
#   --encrypt    encrypt data and metadata (AES-GCM); the default signs them (AES-GMAC)
#   --days N     validity of certificates and permissions (default 3650)
# Then: ROS_SECURITY_KEYSTORE=DIR ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce, or
# launch.sh SCENARIO --secure DIR.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bin=${MAS_BIN:-$root/target/release}
usage() { sed -n '2,18p' "$0" | sed 's/^# \{0,1\}//'; }
case "${1:-}" in -h|--help) usage; exit 0 ;; esac
[ $# -ge 2 ] || { usage >&2; exit 2; }
scenario=$1; dir=$2; shift 2
domain=${ROS_DOMAIN_ID:-0}; encrypt=(); days=3650; sets=()
while [ $# -gt 0 ]; do
  case "$1" in
    --domain) domain="${2:?--domain needs an id}"; shift 2 ;;
    --encrypt) encrypt=(--encrypt); shift ;;
    --days) days="${2:?--days needs a number}"; shift 2
      [[ "$days" =~ ^[1-9][0-9]*$ ]] || { echo "keystore.sh: --days: expected a positive integer, got '$days'" >&2; exit 2; } ;;
    --set) sets+=(--set "${2:?--set needs KEY=VALUE}"); shift 2 ;;
    *) echo "keystore.sh: unknown argument '$1'" >&2; usage >&2; exit 2 ;;
  esac
done
command -v openssl >/dev/null || { echo "keystore.sh: openssl not found (apt-get install openssl)" >&2; exit 2; }
[ -x "$bin/mas" ] || { echo "keystore.sh: $bin/mas not found: run 'cargo build --release' first" >&2; exit 2; }
mkdir -p "$dir/public" "$dir/private" "$dir/enclaves"
chmod 700 "$dir/private"
q() { "$@" >/dev/null 2>"$dir/.openssl.err" || { echo "keystore.sh: $1 $2 failed:" >&2; cat "$dir/.openssl.err" >&2; exit 1; }; }
newkey() { q openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1"; chmod 600 "$1"; }

ca_key=$dir/private/ca.key.pem ca_cert=$dir/public/ca.cert.pem
if [ ! -f "$ca_key" ] || [ ! -f "$ca_cert" ]; then
  newkey "$ca_key"
  q openssl req -x509 -new -sha256 -key "$ca_key" -days "$days" -subj "/CN=mas-consensus keystore CA" -out "$ca_cert"
fi
for role in identity_ca permissions_ca; do
  ln -sfn ca.cert.pem "$dir/public/$role.cert.pem"
  ln -sfn ca.key.pem "$dir/private/$role.key.pem"
done
sign() { q openssl smime -sign -text -in "$1" -out "$2" -signer "$ca_cert" -inkey "$ca_key"; }

now=$(date -u +%Y-%m-%dT%H:%M:%S)
until=$(date -u -d "+$days days" +%Y-%m-%dT%H:%M:%S)
nodes=$("$bin/mas" policy --scenario "$scenario" "${sets[@]}" --domain "$domain" "${encrypt[@]}" \
          --not-before "$now" --not-after "$until" --out "$dir/enclaves") || exit 2
sign "$dir/enclaves/governance.xml" "$dir/enclaves/governance.p7s"
for node in $nodes; do
  e=$dir/enclaves/${node#/}
  if [ ! -f "$e/key.pem" ] || [ ! -f "$e/cert.pem" ]; then
    newkey "$e/key.pem"
    # the subject is CN=<node>, as SROS2 writes it and as the permissions' subject_name says
    q openssl req -new -sha256 -key "$e/key.pem" -subj "/CN=\\$node" -out "$e/cert.csr"
    q openssl x509 -req -sha256 -in "$e/cert.csr" -CA "$ca_cert" -CAkey "$ca_key" -set_serial "0x$(openssl rand -hex 8)" \
      -days "$days" -out "$e/cert.pem"
    rm -f "$e/cert.csr"
  fi
  up=$(printf '%s' "${node#/}" | sed 's|[^/]*|..|g')   # the enclave's depth, e.g. ".." for /plant
  ln -sfn "$up/../public/identity_ca.cert.pem" "$e/identity_ca.cert.pem"
  ln -sfn "$up/../public/permissions_ca.cert.pem" "$e/permissions_ca.cert.pem"
  ln -sfn "$up/governance.p7s" "$e/governance.p7s"
  sign "$e/permissions.xml" "$e/permissions.p7s"
done
rm -f "$dir/.openssl.err"
echo "keystore.sh: $dir: enclaves $(echo $nodes | tr '\n' ' ')for domain $domain ($([ ${#encrypt[@]} -gt 0 ] && echo encrypted || echo signed))" >&2
