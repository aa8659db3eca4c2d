#!/usr/bin/env bash
# RUSTC_WORKSPACE_WRAPPER of the test build (tests/run.sh): cargo calls it as
# `clippy_ours.sh RUSTC ARGS...` for every workspace member. Our crates are compiled by
# clippy-driver, so its lints come with the build; the vendored crates (members only so that
# their unit tests share the build) are compiled by plain rustc, their lints capped.
case "${CARGO_MANIFEST_DIR:-}" in
*/vendor/*) exec "$@" --cap-lints allow ;;
esac
driver=${MAS_CLIPPY_DRIVER:-$(rustup which clippy-driver 2>/dev/null || command -v clippy-driver)}
exec "$driver" "$@"
