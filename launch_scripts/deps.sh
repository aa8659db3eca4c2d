#!/usr/bin/env bash
# What building needs beyond Rust: OpenSSL (headers and pkg-config for DDS Security, the
# `openssl` tool for keystore.sh). As root on Debian, installs what is missing; otherwise names it.
# Sourced or run by run.sh and tests/run.sh.
missing=()
pkg-config --exists openssl 2>/dev/null || missing+=(libssl-dev pkg-config)
command -v openssl >/dev/null || missing+=(openssl)
if [ "${#missing[@]}" -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y -q "${missing[@]}" >/dev/null 2>&1 ||
      { apt-get update -q >/dev/null 2>&1 && apt-get install -y -q "${missing[@]}" >/dev/null; } ||
      { echo "deps.sh: cannot install ${missing[*]}" >&2; exit 1; }
  else
    echo "deps.sh: building needs ${missing[*]} (Debian/Ubuntu: sudo apt-get install ${missing[*]})" >&2
    exit 1
  fi
fi
