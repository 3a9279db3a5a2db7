#!/usr/bin/env bash
# docs/security.md, written whole: the decoders' fuzz table (`cargo bench
# --workspace --bench decoders`: every decoder that takes bytes from
# outside, 10^6 mutated inputs each by default) and the access-control
# matrix of the secure profile (apps/robot_node/tests/secure.rs: who tried
# what, what got through), with the commit, the date and the machine.
#
#   scripts/security-figures.sh            # 10^6 inputs per decoder
#   scripts/security-figures.sh 20000      # a shorter check (not the figures)
#
# Run it from a clean checkout (the figures name the commit they measured).
# It shares its release build with scripts/figures.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
inputs=${1:-1000000}
[[ $inputs =~ ^[0-9]+$ ]] || { echo "security-figures: INPUTS must be a number (got '$inputs')" >&2; exit 2; }
if [[ -n $(git status --porcelain --untracked-files=no) ]]; then
  echo "security-figures: commit your changes first: the figures name the commit they measured" >&2
  exit 1
fi
out=docs/security.md
[[ $inputs -lt 1000000 ]] && out=$(mktemp --suffix=.md)
commit=$(git rev-parse --short HEAD)
date=$(date -u '+%Y-%m-%d %H:%M UTC')
cpu=$(lscpu | sed -n 's/^Model name: *//p' | head -n 1)
machine="$cpu, $(nproc) cores, $(free -g | awk '/^Mem:/ {print $2}') GiB, $(uname -sr)"
echo "security-figures: building (bench profile, shared with scripts/figures.sh)" >&2
cargo bench --workspace --no-run -q
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# The matrix first: a failure there costs seconds, not the fuzz run.
echo "security-figures: the access-control matrix" >&2
if ! cargo test -q -p robot_node --test secure -- --nocapture >"$work/secure.log" 2>&1; then
  echo "security-figures: the secure profile's test failed:" >&2
  tail -n 40 "$work/secure.log" >&2
  exit 1
fi
matrix=$(grep '^|' "$work/secure.log" || true)
[[ -n $matrix ]] || { echo "security-figures: the secure profile's test printed no matrix" >&2; exit 1; }
began=$(date +%s)
# Two runs side by side, one per core, of about the same length.
echo "security-figures: fuzzing every decoder, $inputs inputs each" >&2
run() { cargo bench -q --workspace --bench decoders -- "$@" | grep '^| `\|^    panic'; }
(
  for t in mcap/open mcap/validate mcap/quick_summary; do run "$inputs" "$t"; done >"$work/a1"
  run "$inputs" checkpoint/json >"$work/a2"
) &
a=$!
(
  for t in cdr/ damiao/; do run "$inputs" "$t"; done >"$work/b1"
  run "$inputs" mcap/recover >"$work/b2"
  for t in toml/ checkpoint/safetensors; do run "$inputs" "$t"; done >"$work/b3"
) &
b=$!
wait "$a" || { echo "security-figures: a decoder panicked:" >&2; cat "$work"/a* >&2; exit 1; }
wait "$b" || { echo "security-figures: a decoder panicked:" >&2; cat "$work"/b* >&2; exit 1; }
fuzz=$(
  echo "| decoder | inputs | accepted | refused | panics | largest allocation | largest seed | inputs/s |"
  echo "|---|---:|---:|---:|---:|---:|---:|---:|"
  cat "$work/b1" "$work/a1" "$work/b2" "$work/b3" "$work/a2"
)
fuzz_secs=$(($(date +%s) - began))
{
  echo "# Security figures"
  echo
  echo "Written by \`scripts/security-figures.sh\` at commit $commit, $date, on $machine."
  echo "Do not edit by hand: rerun the script."
  echo
  echo "## Decoders under mutation"
  echo
  echo "\`cargo bench --workspace --bench decoders -- $inputs NAME\` (tests/fuzz; two runs side by side, $fuzz_secs s): each decoder fed"
  echo "its real samples, then mutations of them (bit flips, random and boundary bytes, 32-bit"
  echo "length fields set to 0, 2^31 or 2^32-1, insertions, deletions, truncations, splices), from"
  echo "a fixed seed. *Refused* means a named error; *largest allocation* is the largest single"
  echo "allocation any input caused (requests above 1 GiB are refused by the harness's allocator,"
  echo "which would abort the run). What the harness found and what was fixed: [tests/fuzz/README.md](../tests/fuzz/README.md)."
  echo
  echo "$fuzz"
  echo
  echo "## Who may move the arms: the access-control matrix"
  echo
  echo "\`cargo test -p robot_node --test secure\`: the node on simulated arms in the secure profile"
  echo "(mutual TLS over QUIC on loopback, access rules by certificate name, default deny); the"
  echo "node's own counters tell what reached it."
  echo
  echo "$matrix"
} >"$out"
echo "security-figures: wrote $out" >&2
