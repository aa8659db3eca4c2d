#!/usr/bin/env bash
# Makes headless Chromium (Debian's `chromium`) available to the report's page test
# (agents/tests/report_page.rs), which skips with a note when it is absent and this script
# could not install it (not root, no apt).
#
#   bash tests/report/setup_chromium.sh    # idempotent; a warm run takes well under 1 s
#
# The version is pinned; when Debian's archive no longer has it (security updates replace it),
# the candidate is installed and the difference is printed.
# Environment: MAS_CHROMIUM  a browser to use instead (then nothing is installed).
set -euo pipefail
PIN=156.0.8078.159-1~deb12u1
say() { echo "[chromium-setup] $*"; }
# one set-up at a time (test processes and run.sh may call it together)
exec 9>/tmp/mas-chromium-setup.lock
flock 9
if [ -n "${MAS_CHROMIUM:-}" ]; then
  say "MAS_CHROMIUM=$MAS_CHROMIUM: nothing to install"; exit 0
fi
if command -v chromium >/dev/null; then
  say "present: $(chromium --version 2>/dev/null || echo chromium)"; exit 0
fi
if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
  say "chromium is missing and cannot be installed here (needs root and apt-get)"; exit 0
fi
t0=$(date +%s)
export DEBIAN_FRONTEND=noninteractive
# waits for the dpkg lock (tests/ros2/setup.sh may install beside it)
install() { apt-get install -y -q -o DPkg::Lock::Timeout=300 --no-install-recommends "$@" >/dev/null; }
if ! install "chromium=$PIN" 2>/dev/null; then
  apt-get update -q -o DPkg::Lock::Timeout=300 >/dev/null 2>&1 || true
  if ! install "chromium=$PIN" 2>/dev/null; then
    say "the pinned chromium $PIN is not in the archive: installing $(apt-cache policy chromium | sed -n 's/ *Candidate: //p')"
    install chromium
  fi
fi
say "installed $(chromium --version 2>/dev/null) in $(( $(date +%s) - t0 )) s"
