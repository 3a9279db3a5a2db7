#!/usr/bin/env bash
# Dependency hygiene, run by .ci/run after clippy:
# - cargo deny (deny.toml): every licence on the allow list, no unknown
#   registry or git source, no wildcard version; duplicate versions are
#   listed, not fatal (zenoh, candle and eframe bring some). Advisories are
#   not checked: the RustSec database is on GitHub, out of the CI machines'
#   reach (run `cargo deny check advisories` where it is not).
# - versions only in the root Cargo.toml: a member names a dependency with
#   `.workspace = true`, never a version of its own.
# - cargo doc --no-deps of the libraries with warnings denied: broken
#   intra-doc links fail (the binaries' doc comments are their --help text).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/lib/cargo-deny.sh --log-level error check licenses bans sources
echo "check-deps: licences, bans and sources ok"
bad=$(grep -nE '^[a-zA-Z0-9_-]+ *= *("|\{ *(version|path) *=)' */*/Cargo.toml tests/Cargo.toml | grep -v '^[^:]*:[0-9]*:\(name\|version\|edition\|description\|license\|rust-version\|publish\|path\|harness\|required-features\|test\|bench\|doc\) ' || true)
if [[ -n $bad ]]; then
  echo "check-deps: a member pins a dependency itself; give the version in the root Cargo.toml's [workspace.dependencies] and write NAME.workspace = true:" >&2
  echo "$bad" >&2
  exit 1
fi
echo "check-deps: every dependency version is the workspace's"
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --lib -q
echo "check-deps: cargo doc --no-deps clean"
