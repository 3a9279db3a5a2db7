#!/usr/bin/env bash
# The robot node's 1 kHz loop and its state delivery, each beside its
# reference, on this machine:
# 1. the node alone on four simulated arms for SECONDS (1000 cycles a
#    second), its own end-of-run report (cycles, overruns, cycle period and
#    work p50/p99/p99.9/max): the release build with ordinary scheduling,
#    then with --realtime-priority 50 --lock-memory where the system allows
#    it, then the same two for the dev build that the main command
#    (scripts/run-sim.sh) and the tests share;
# 2. the robot node benchmark (`cargo bench -p robot_node`) for SECONDS
#    with the real-time options: CAN-feedback stamp -> ArmState received in
#    another process against raw Zenoh one way in the same run, and the ratio.
#
#   scripts/node-loop-figures.sh [--write] [SECONDS]   (default 100 s:
#                                 100 000 cycles a run, about 11 minutes)
#
# --write puts the figures into apps/robot_node/README.md between its
# node-loop-figures markers, with the commit, the date and the machine;
# commit first. Run it on an idle machine: the figures are of the node, not
# of what else runs.
set -euo pipefail
cd "$(dirname "$0")/.."
case "${1:-}" in -h | --help) sed -n '2,/^set -euo/p' "$0" | sed '$d'; exit 0 ;; esac
write=false
if [[ ${1:-} == --write ]]; then
  write=true
  shift
fi
secs=${1:-100}
[[ $secs =~ ^[0-9]+$ && $secs -ge 5 ]] || { echo "node-loop-figures: SECONDS must be a whole number, at least 5 (got '$secs')" >&2; exit 2; }
name=node-loop-figures
source scripts/lib/figures-stamp.sh

echo "node-loop-figures: building the release node and the benchmark, then the dev build (the tests' and the main command's)" >&2
cargo bench -q -p robot_node --bench robot_node --no-run
source scripts/lib/test-build.sh
release=target/release/openarm-node dev=$bin/openarm-node
sock=$(mktemp -u /tmp/openarm-loop-XXXXXX.sock)
rt_args=(--realtime-priority 50 --lock-memory)
rt_allowed=true
if ! "$release" --sim --robot loop_probe --listen "unixsock-stream/$sock" --duration-secs 0.1 "${rt_args[@]}" >/dev/null 2>"$sock.err"; then
  rt_allowed=false
  echo "node-loop-figures: the real-time runs are left out: $(cat "$sock.err")" >&2
fi
rm -f "$sock.err"

# run NAME BINARY ARGS...: the node's own "in all" report of a SECONDS run.
run() {
  local name=$1 binary=$2
  shift 2
  local report
  report=$("$binary" --sim --robot loop_figures --listen "unixsock-stream/$sock" --duration-secs "$secs" "$@" 2>&1 >/dev/null |
    sed -n 's/^openarm-node: in all: //p')
  echo "| $name | ${report:-no report (the node failed)} |"
}
table=$(
  echo "| build, scheduling | the node's report over the run |"
  echo "|---|---|"
  run "release, ordinary" "$release"
  $rt_allowed && run "release, \`${rt_args[*]}\`" "$release" "${rt_args[@]}"
  run "dev (the main command's), ordinary" "$dev"
  $rt_allowed && run "dev (the main command's), \`${rt_args[*]}\`" "$dev" "${rt_args[@]}"
)
bench_args=""
$rt_allowed && bench_args="${rt_args[*]}"
delivery=$(OPENARM_BENCH_NODE_ARGS="$bench_args" cargo bench -q -p robot_node --bench robot_node -- "$secs")
header="\`scripts/node-loop-figures.sh $secs\` at commit $commit, $date, on $machine; the node alone, $secs s a run ($((secs * 1000)) cycles due), then the benchmark with \`${bench_args:-no real-time options}\`."
body=$(printf '%s\n\n%s\n\n```text\n%s\n```' "$header" "$table" "$delivery")
echo "$body"
if $write; then
  readme=apps/robot_node/README.md
  python3 scripts/lib/write-block.py "$readme" node-loop-figures "$body"
  echo "node-loop-figures: wrote the figures into $readme" >&2
fi
