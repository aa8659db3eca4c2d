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
# mdbook (pinned, cached) for the docs test, beside the build too
bash tests/docs/setup.sh >target/docs-setup.log 2>&1 &
docs_setup=$!
# the live view test's client, the Foxglove app's npm packages (pinned, cached): beside the build too
bash tests/live/setup.sh >target/live-setup.log 2>&1 &
live_setup=$!
# headless Chromium for the report page's test (tests/tests/report_page.rs), beside the build too
bash tests/report/setup_chromium.sh >target/chromium-setup.log 2>&1 &
chromium_setup=$!
# formatting: rustfmt.toml's style, checked, never rewritten here
# of the default members (ours), not of the vendored crates
mapfile -t packages < <(cargo metadata --no-deps --format-version 1 | grep -o '"workspace_default_members":\[[^]]*\]' |
  grep -oE '"[^"]+"' | sed -E '1d; s/"//g; s|.*/([^/#]*)#([^@]*@)?.*|-p \1 \2|; s|-p [^ ]* (.+)@|-p \1|' | tr ' ' '\n' | grep .)
cargo fmt --check "${packages[@]}" || { echo "tests/run.sh: cargo fmt --check failed (run cargo fmt ${packages[*]})" >&2; status=1; }
# ONE release build (two cargo calls, one feature resolution, nothing compiled twice): the whole
# workspace, with the vendored crates' unit tests; of the vendored crates neither examples nor
# integration tests (not what their patches are tested by: vendor/*/PATCHED.md). Our crates are
# compiled by clippy-driver (tests/clippy_ours.sh), so its lints, warnings as errors, come with
# the build; everything else by rustc as always. The tests below run exactly these artifacts.
export MAS_CLIPPY_DRIVER
MAS_CLIPPY_DRIVER=$(rustup which clippy-driver 2>/dev/null || command -v clippy-driver) ||
  { echo "tests/run.sh: clippy-driver not found (rustup component add clippy)" >&2; exit 1; }
export RUSTC_WORKSPACE_WRAPPER=$root/tests/clippy_ours.sh
export CLIPPY_ARGS=-D__CLIPPY_HACKERY__warnings__CLIPPY_HACKERY__
# our examples and integration tests, by file (cargo names them after it)
ours() { # KIND DIR-NAME
  find . \( -path ./vendor -o -path ./target -o -path ./.git \) -prune -o -regex ".*/$2/[^/]*\.rs" -print |
    sed -E "s|.*/([^/]*)\.rs\$|--$1 \1|" | sort
}
mapfile -t tests < <(ours test tests | tr ' ' '\n')
mapfile -t examples < <(ours example examples | tr ' ' '\n')
selection=(--release --workspace --lib --bins "${tests[@]}")
{ cargo build --timings --release --workspace --lib --bins --benches "${examples[@]}" &&
  cargo test --timings --no-run "${selection[@]}"; } || { echo "tests/run.sh: the build or clippy failed" >&2; exit 1; }
# retried, skipped and noting tests write here (systest::note); printed at the end
wait $ros2_setup || { echo "tests/run.sh: tests/ros2/setup.sh failed:" >&2; tail -20 target/ros2-setup.log >&2; status=1; }
wait $docs_setup || { echo "tests/run.sh: tests/docs/setup.sh failed:" >&2; tail -20 target/docs-setup.log >&2; status=1; }
wait $live_setup || { echo "tests/run.sh: tests/live/setup.sh failed:" >&2; tail -20 target/live-setup.log >&2; status=1; }
wait $chromium_setup || { echo "tests/run.sh: tests/report/setup_chromium.sh failed:" >&2; tail -20 target/chromium-setup.log >&2; status=1; }
: >target/test-notes.txt
# cargo nextest runs every test in a process of its own, three at a time (.config/nextest.toml);
# without it, cargo test runs one test binary at a time
if cargo nextest --version >/dev/null 2>&1; then
  set +e
  cargo nextest run "${selection[@]}" --no-fail-fast "$@" 2>&1 | tee target/tests.log
  [ "${PIPESTATUS[0]}" = 0 ] || status=1
  set -e
  echo "== the slowest tests =="
  grep -E '^ +PASS|^ +FAIL' target/tests.log | sort -t'[' -k2 -rn | head -12 || true
else
  echo "tests/run.sh: cargo-nextest not found (cargo install cargo-nextest --locked): cargo test, one test binary at a time"
  cargo test "${selection[@]}" --no-fail-fast "$@" || status=$?
fi
# a test must not leave a process of ours behind
left=$(pgrep -a -f "^$root/target/release/(leader|follower|plant|recorder|live|mas|examples/pingpong)( |\$)" || true)
[ -z "$left" ] || { echo "tests/run.sh: processes left behind by the tests:" >&2; echo "$left" >&2; status=1; }
# the vendored crates are their crates.io releases plus their numbered patches (their unit tests
# ran above, with ours)
bash vendor/check_patches.sh || status=$?
# why each failing test failed, last, where a shortened CI log still shows it: its panic
# message, at most 12 lines of it
if [ -f target/tests.log ] && grep -q "panicked at" target/tests.log; then
  echo
  echo "== why the failing tests failed (from target/tests.log) =="
  awk '/panicked at/ { n = 12 } /stack backtrace:|^ *note: run with/ { n = 0 } n > 0 { print; n-- }' target/tests.log
fi
echo
echo "== tests that were retried, skipped or noted a measurement (target/test-notes.txt) =="
if [ -s target/test-notes.txt ]; then cat target/test-notes.txt; else echo "(none)"; fi
exit $status
