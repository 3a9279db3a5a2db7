#!/usr/bin/env bash
# The cold test build, measured: `cargo test --workspace --no-run --timings`
# (what scripts/test.sh and scripts/run-sim.sh build) in a fresh target
# directory, its CPU time (user + system of cargo and every compiler it
# ran), its wall time, and the compile time per stack (zenoh, the console,
# candle, ...: scripts/lib/build-stacks.py) with the crates compiled in
# more than one version.
#
#   scripts/build-timings.sh [--write]   (about 14 min on 2 cores; about
#                                         10 GB in target/cold-build, removed after)
#
# --write writes docs/build.md whole, with the commit, the date and the
# machine (commit first). Run it on an idle machine: CPU-s barely depend on
# the load, the wall time does.
set -euo pipefail
cd "$(dirname "$0")/.."
write=false
case "${1:-}" in
  "") ;;
  --write) write=true ;;
  -h | --help) sed -n '2,/^set -euo/p' "$0" | sed '$d'; exit 0 ;;
  *) echo "build-timings: unknown argument '$1' (--write, --help or nothing)" >&2; exit 2 ;;
esac
name=build-timings
source scripts/lib/figures-stamp.sh
machine="$machine, $(rustc --version)"
dir=target/cold-build
rm -rf "$dir"
trap 'rm -rf "$dir"' EXIT
echo "build-timings: cold build into $dir (the sources are fetched first, so the download is not timed)" >&2
cargo fetch -q
# CPU time of the whole process tree, from the kernel's accounting of waited-for children.
read -r cpu wall < <(CARGO_TARGET_DIR=$dir python3 -c '
import resource, subprocess, sys, time
t = time.monotonic()
rc = subprocess.run(["cargo", "test", "--workspace", "--no-run", "--timings", "-q"]).returncode
wall = time.monotonic() - t
u = resource.getrusage(resource.RUSAGE_CHILDREN)
if rc:
    sys.exit(rc)
print(f"{u.ru_utime + u.ru_stime:.1f} {wall:.1f}")
')
report=$(ls -t "$dir"/cargo-timings/cargo-timing-*.html | head -n 1)
body=$(python3 scripts/lib/build-stacks.py "$report" "$cpu" "$wall")
doc=$(cat <<EOF
# The cold test build

Written whole by \`scripts/build-timings.sh --write\` at commit $commit, $date, on $machine. Rerun it to refresh this file; do not edit it by hand.

The build measured is \`cargo test --workspace --no-run\` from nothing (sources already downloaded): the dev profile of \`Cargo.toml\` (dependencies at opt-level 1 without debug info, the control loop's, the simulator's, candle's and the image pipeline's crates at opt-level 2–3), every library, binary and test of the workspace. It is the one build that \`scripts/test.sh\` and the main command \`scripts/run-sim.sh\` share: after either, the other compiles nothing.

$body
EOF
)
echo "$doc"
if $write; then
  printf '%s\n' "$doc" > docs/build.md
  echo "build-timings: wrote docs/build.md" >&2
fi
