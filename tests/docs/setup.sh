#!/usr/bin/env bash
# Makes mdbook (pinned) available to the docs test (tests/tests/docs.rs), which builds the book
# under docs/. Cached and idempotent: a warm run takes well under a second; a cold one compiles
# mdbook from crates.io (about 2.5 min on 2 cores; tests/run.sh runs it beside the build).
#
#   bash tests/docs/setup.sh               # installs when missing
#   bash tests/docs/setup.sh --print-path  # the same, then prints only the binary's path
#
# Environment:
#   MAS_MDBOOK_ROOT  install root (default ~/.cache/mas-consensus/mdbook-$VERSION)
# Features: only `search` (the book's search box); not `serve` or `watch` (a web server and a
# file watcher the test does not use).
set -euo pipefail
VERSION=0.5.4
ROOT="${MAS_MDBOOK_ROOT:-$HOME/.cache/mas-consensus/mdbook-$VERSION}"
BIN="$ROOT/bin/mdbook"
print_path=false
case "${1:-}" in
  --print-path) print_path=true ;;
  "") ;;
  *) echo "usage: tests/docs/setup.sh [--print-path]" >&2; exit 2 ;;
esac
say() { if $print_path; then echo "[docs-setup] $*" >&2; else echo "[docs-setup] $*"; fi; }
mkdir -p "$(dirname "$ROOT")"
# one install at a time; a second caller waits, then finds it done
exec 9>"$ROOT.lock"
flock 9
if [ -x "$BIN" ] && [ "$("$BIN" --version 2>/dev/null)" = "mdbook v$VERSION" ]; then
  say "mdbook $VERSION at $BIN"
  if $print_path; then echo "$BIN"; fi
  exit 0
fi
T0=$(date +%s)
say "installing mdbook $VERSION into $ROOT"
cd "$(dirname "$ROOT")" # not inside the workspace: crates.io's mdbook with its own lock file
cargo install mdbook --locked --version "$VERSION" --no-default-features --features search \
  --root "$ROOT" --force >&2
[ "$("$BIN" --version)" = "mdbook v$VERSION" ] || { echo "[docs-setup] ERROR: $BIN is not mdbook $VERSION" >&2; exit 1; }
say "mdbook $VERSION installed in $(($(date +%s) - T0)) s"
if $print_path; then echo "$BIN"; fi
