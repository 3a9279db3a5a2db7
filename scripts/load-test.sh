#!/usr/bin/env bash
# The promise that the suite holds on a busy machine: scripts/test.sh N times
# in a row (default 5) with a CPU hog on every core beside it
# (stress-ng --cpu $(nproc), at the same priority as the tests). Stops at the
# first failure and prints the end of its log; each run's log is kept in
# target/load-test/run-<i>.log. Run scripts/setup.sh once first.
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:-5}
command -v stress-ng >/dev/null || { echo "load-test: stress-ng is missing: run scripts/setup.sh" >&2; exit 1; }
mkdir -p target/load-test
stress-ng --cpu "$(nproc)" --timeout 0 >/dev/null 2>&1 &
hog=$!
trap 'kill "$hog" 2>/dev/null || true' EXIT
for i in $(seq 1 "$runs"); do
  start=$(date +%s)
  echo "load-test: run $i of $runs, stress-ng --cpu $(nproc) beside it ($(date -u +%H:%M:%S) UTC)"
  if ! scripts/test.sh >"target/load-test/run-$i.log" 2>&1; then
    echo "load-test: run $i FAILED after $(($(date +%s) - start)) s; the end of target/load-test/run-$i.log:"
    tail -n 60 "target/load-test/run-$i.log"
    exit 1
  fi
  echo "load-test: run $i passed in $(($(date +%s) - start)) s"
done
echo "load-test: $runs of $runs runs of scripts/test.sh passed under load"
