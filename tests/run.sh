#!/usr/bin/env bash
# The test command (README): builds in release and runs every test of the workspace.
# Multi-process tests spawn the real binaries, each on its own ROS_DOMAIN_ID.
set -euo pipefail
cd "$(dirname "$0")/.."
# the several-hosts test (tests/tests/netns.rs) needs ip and nft; as root, install what is missing
if [ "$(id -u)" = 0 ] && { ! command -v nft >/dev/null || ! command -v ip >/dev/null; }; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get install -y -q nftables iproute2 >/dev/null 2>&1 ||
    { apt-get update -q >/dev/null 2>&1 && apt-get install -y -q nftables iproute2 >/dev/null; }
fi
bash launch_scripts/deps.sh
cargo build --release --workspace --bins
# retried, skipped and noting tests write here (systest::note); printed at the end
mkdir -p target && : >target/test-notes.txt
status=0
cargo test --release --workspace --no-fail-fast "$@" || status=$?
echo
echo "== tests that were retried, skipped or noted a measurement (target/test-notes.txt) =="
if [ -s target/test-notes.txt ]; then cat target/test-notes.txt; else echo "(none)"; fi
exit $status
