#!/usr/bin/env bash
# The test command (README): builds in release and runs every test of the workspace.
# Multi-process tests spawn the real binaries, each on its own ROS_DOMAIN_ID.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
# the several-hosts test (tests/tests/netns.rs) needs ip and nft; as root, install what is missing
if [ "$(id -u)" = 0 ] && { ! command -v nft >/dev/null || ! command -v ip >/dev/null; }; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get install -y -q nftables iproute2 >/dev/null 2>&1 ||
    { apt-get update -q >/dev/null 2>&1 && apt-get install -y -q nftables iproute2 >/dev/null; }
fi
bash launch_scripts/deps.sh
status=0
# the real ROS 2 the interop tests run against (a venv of PyPI wheels, cached): set up beside
# the build, which it does not need
mkdir -p target
bash tests/ros2/setup.sh >target/ros2-setup.log 2>&1 &
ros2_setup=$!
# formatting: rustfmt.toml's style, checked, never rewritten here
cargo fmt --all --check || { echo "tests/run.sh: cargo fmt --all --check failed (run cargo fmt --all)" >&2; status=1; }
# ONE release build of every target (binaries, tests, examples, benches): clippy-driver compiles
# the workspace's own crates, so its lints, warnings as errors, come with the build; the
# dependencies are compiled by rustc as always. cargo test below runs exactly these artifacts.
RUSTC_WORKSPACE_WRAPPER=$(rustup which clippy-driver 2>/dev/null || command -v clippy-driver) ||
  { echo "tests/run.sh: clippy-driver not found (rustup component add clippy)" >&2; exit 1; }
export RUSTC_WORKSPACE_WRAPPER
export CLIPPY_ARGS=-D__CLIPPY_HACKERY__warnings__CLIPPY_HACKERY__
cargo build --release --workspace --all-targets || { echo "tests/run.sh: the build or clippy failed" >&2; exit 1; }
# retried, skipped and noting tests write here (systest::note); printed at the end
wait $ros2_setup || { echo "tests/run.sh: tests/ros2/setup.sh failed:" >&2; tail -20 target/ros2-setup.log >&2; status=1; }
: >target/test-notes.txt
# cargo nextest runs every test in a process of its own, three at a time (.config/nextest.toml);
# without it, cargo test runs one test binary at a time
if cargo nextest --version >/dev/null 2>&1; then
  set +e
  cargo nextest run --release --workspace --no-fail-fast "$@" 2>&1 | tee target/tests.log
  [ "${PIPESTATUS[0]}" = 0 ] || status=1
  set -e
  echo "== the slowest tests =="
  grep -E '^ +PASS|^ +FAIL' target/tests.log | sort -t'[' -k2 -rn | head -12 || true
else
  echo "tests/run.sh: cargo-nextest not found (cargo install cargo-nextest --locked): cargo test, one test binary at a time"
  cargo test --release --workspace --no-fail-fast "$@" || status=$?
fi
# a test must not leave a process of ours behind
left=$(pgrep -a -f "^$root/target/release/(leader|follower|plant|recorder|mas|examples/pingpong)( |\$)" || true)
[ -z "$left" ] || { echo "tests/run.sh: processes left behind by the tests:" >&2; echo "$left" >&2; status=1; }
# the vendored crates (outside the workspace): each is its crates.io release plus its numbered
# patches, and their own unit tests pass. They are tested from a copy under target/ (their own
# directories stay as vendored) with the workspace's lock, features and release profile, so the
# dependencies built above are the ones tested. Which tests run: vendor/*/PATCHED.md, "Unit tests".
bash vendor/check_patches.sh || status=$?
# the vendored crates are not ours to lint
unset RUSTC_WORKSPACE_WRAPPER CLIPPY_ARGS
vendor_unit_tests() { # NAME CARGO-TEST-ARGS...
  local name=$1 copy="$root/target/vendor-tests/$1"; shift
  mkdir -p "$copy"
  # only files whose content changed are copied (and so get a newer time than the last build):
  # an unchanged crate is not rebuilt, a changed one always is
  (cd "vendor/$name" && find . -path ./target -prune -o -type f -print) | while IFS= read -r f; do
    case "$f" in ./Cargo.toml | ./Cargo.lock) continue ;; esac
    cmp -s "vendor/$name/$f" "$copy/$f" || { mkdir -p "$(dirname "$copy/$f")" && cp "vendor/$name/$f" "$copy/$f"; }
  done
  # its manifest, in a workspace of its own (not a stray member of ours)
  { cat "vendor/$name/Cargo.toml"; printf '\n[workspace]\n'; } >"$copy/Cargo.toml.new"
  if cmp -s "$copy/Cargo.toml.new" "$copy/Cargo.toml"; then rm "$copy/Cargo.toml.new"; else mv "$copy/Cargo.toml.new" "$copy/Cargo.toml"; fi
  # the workspace's lock (cargo adds the crate's dev-dependencies to the copy): again only when ours changed
  cmp -s Cargo.lock "$copy/Cargo.lock.workspace" || { cp Cargo.lock "$copy/Cargo.lock" && cp Cargo.lock "$copy/Cargo.lock.workspace"; }
  (cd "$copy" && CARGO_PROFILE_RELEASE_DEBUG=1 CARGO_PROFILE_RELEASE_CODEGEN_UNITS=4 \
    cargo test --release --lib --target-dir "$root/target" "$@") || status=$?
}
vendor_unit_tests rustdds --features mio_1,security
vendor_unit_tests ros2-client --features security --config "patch.crates-io.rustdds.path=\"$root/vendor/rustdds\""
echo
echo "== tests that were retried, skipped or noted a measurement (target/test-notes.txt) =="
if [ -s target/test-notes.txt ]; then cat target/test-notes.txt; else echo "(none)"; fi
exit $status
