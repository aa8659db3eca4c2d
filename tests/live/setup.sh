#!/usr/bin/env bash
# Installs the live view test client's npm packages (the Foxglove app's own WebSocket client and
# ROS 2 decoder: tests/live/package.json, versions pinned by the committed package-lock.json)
# into tests/live/node_modules with `npm ci`. Idempotent: skipped while the lock file's hash
# matches the stamp left by the last install (a warm run takes well under a second).
#
#   bash tests/live/setup.sh
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
say() { echo "[live-setup] $*"; }
die() { echo "[live-setup] ERROR: $*" >&2; exit 1; }
# on Debian as root, what is missing is installed
if [ "$(id -u)" = 0 ] && ! { command -v node && command -v npm; } >/dev/null; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get install -y -q -o DPkg::Lock::Timeout=300 nodejs npm >/dev/null 2>&1 ||
    { apt-get update -q >/dev/null 2>&1 && apt-get install -y -q -o DPkg::Lock::Timeout=300 nodejs npm >/dev/null; } || true
fi
command -v node >/dev/null || die "node not found: the live view test needs Node.js >= 18 (Debian: apt-get install nodejs npm)"
command -v npm >/dev/null || die "npm not found (Debian: apt-get install npm)"
major=$(node -p 'process.versions.node.split(".")[0]')
[ "$major" -ge 18 ] || die "node $(node --version) is too old: the live view test needs Node.js >= 18"
# one set-up at a time (test processes run in parallel): a second caller waits, then finds it done
mkdir -p "$here/../../target"
exec 9>"$here/../../target/live-setup.lock"
flock 9
stamp="$here/node_modules/.mas-setup-stamp"
want=$(sha256sum "$here/package-lock.json" | cut -d' ' -f1)
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
  say "up to date ($(node --version))"
  exit 0
fi
t0=$(date +%s)
(cd "$here" && npm ci --no-audit --no-fund --ignore-scripts --loglevel=error)
(cd "$here" && node --input-type=module -e 'for (const p of ["@foxglove/ws-protocol", "@foxglove/rosmsg2-serialization", "@foxglove/rosmsg", "ws"]) await import(p)') ||
  die "the installed packages do not load"
echo "$want" >"$stamp"
say "installed in $(( $(date +%s) - t0 )) s"
