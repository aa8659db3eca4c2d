#!/usr/bin/env bash
# RUSTC_WORKSPACE_WRAPPER of the test build (tests/run.sh): cargo calls it as
# `clippy_ours.sh RUSTC ARGS...` for every workspace member. Our crates are compiled by
# clippy-driver, so its lints come with the build; the vendored crates (members only so that
# their unit tests share the build) by plain rustc, their lints capped. A unit-test harness
# (a crate root under src/ compiled with --test: the product's code again, with its tests) is
# optimised at level 1, not 3: it runs for seconds, and compiling RustDDS's at level 3 alone
# took 108 s of the build's CPU.
extra=()
test=0 root_in_src=0
for a in "$@"; do
  case "$a" in
  --test) test=1 ;;
  */src/*.rs | src/*.rs) root_in_src=1 ;;
  esac
done
[ "$test$root_in_src" = 11 ] && extra=(-C opt-level=1)
case "${CARGO_MANIFEST_DIR:-}" in
*/vendor/*) exec "$@" --cap-lints allow "${extra[@]}" ;;
esac
driver=${MAS_CLIPPY_DRIVER:-$(rustup which clippy-driver 2>/dev/null || command -v clippy-driver)}
exec "$driver" "$@" "${extra[@]}"
