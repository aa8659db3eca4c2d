#!/usr/bin/env bash
# The test command (README): builds in release and runs every test of the workspace.
# Multi-process tests spawn the real binaries, each on its own ROS_DOMAIN_ID.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --workspace --bins
cargo test --release --workspace --no-fail-fast "$@"
