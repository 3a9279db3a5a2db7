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
began=$(date +%s)
echo "security-figures: fuzzing every decoder, $inputs inputs each" >&2
fuzz=$(cargo bench -q --workspace --bench decoders -- "$inputs")
fuzz_secs=$(($(date +%s) - began))
echo "security-figures: the access-control matrix" >&2
matrix=$(cargo test -q -p robot_node --test secure -- --nocapture 2>/dev/null | grep '^|')
[[ -n $matrix ]] || { echo "security-figures: the secure profile's test printed no matrix" >&2; exit 1; }
{
  echo "# Security figures"
  echo
  echo "Written by \`scripts/security-figures.sh\` at commit $commit, $date, on $machine."
  echo "Do not edit by hand: rerun the script."
  echo
  echo "## Decoders under mutation"
  echo
  echo "\`cargo bench --workspace --bench decoders -- $inputs\` (tests/fuzz; $fuzz_secs s): each decoder fed"
  echo "its real samples, then mutations of them (bit flips, random and boundary bytes, 32-bit"
  echo "length fields set to 0, 2^31 or 2^32-1, insertions, deletions, truncations, splices), from"
  echo "a fixed seed. *Refused* means a named error; *largest allocation* is the largest single"
  echo "allocation any input caused (requests above 1 GiB are refused by the harness's allocator,"
  echo "which would abort the run)."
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
