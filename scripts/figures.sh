#!/usr/bin/env bash
# Every speed figure the READMEs cite, measured again by the benchmarks in
# the repo and written whole into docs/benchmarks.md, with the commit, the
# date and the machine. The READMEs quote no speed figure of their own:
# they link to the section of docs/benchmarks.md that holds it, and the
# script dates those links ("Last run: DATE, commit C.").
#
#   scripts/figures.sh            # everything (about 40 min on 2 cores, the
#                                 # release build included)
#   scripts/figures.sh --quick    # shorter runs of each (a check, not the figures)
#   scripts/figures.sh --with-policy-suite
#                                 # also apps/policy/BENCHMARKS.md (the policy's
#                                 # success rates: `policy bench suite`, 90 min more)
#
# Run it on a quiet machine, from a clean checkout (the figures name the
# commit they measured): nothing else may compete for the CPU.
#
# apps/policy/BENCHMARKS.md (success rates, not speed) is written whole by
# `policy bench suite`; --with-policy-suite runs it too, last.
set -euo pipefail
cd "$(dirname "$0")/.."
quick=false
policy_suite=false
for arg in "$@"; do
  case "$arg" in
    --quick) quick=true ;;
    --with-policy-suite) policy_suite=true ;;
    *) echo "figures: unknown argument '$arg' (--quick, --with-policy-suite)" >&2; exit 2 ;;
  esac
done
if [[ -n $(git status --porcelain --untracked-files=no) ]]; then
  echo "figures: commit your changes first: the figures name the commit they measured" >&2
  exit 1
fi
out=docs/benchmarks.md
secs=10 frames=300 kill_runs=10 collector_secs=10
if $quick; then
  secs=2 frames=30 kill_runs=2 collector_secs=2
  out=$(mktemp --suffix=.md)
fi
commit=$(git rev-parse --short HEAD)
date=$(date -u '+%Y-%m-%d %H:%M UTC')
cpu=$(lscpu | sed -n 's/^Model name: *//p' | head -n 1)
machine="$cpu, $(nproc) cores, $(free -g | awk '/^Mem:/ {print $2}') GiB, $(uname -sr)"
began=$(date +%s)

# Build once, with the workspace's features (a per-package build would
# resolve other features and compile zenoh, candle and eframe again).
echo "figures: building the benchmarks and the binaries (bench profile)" >&2
cargo bench --workspace --no-run -q
cargo build --profile bench --workspace --bins -q
bin=${CARGO_TARGET_DIR:-target}/release

body=$(mktemp)
trap 'rm -f "$body"' EXIT
# section TITLE WHAT -- COMMAND...: its stdout into the document (the
# title's GitHub anchor is what the READMEs link to).
section() {
  local title=$1 what=$2
  shift 3
  echo "figures: $title: $*" >&2
  local started
  started=$(date +%s)
  {
    echo "## $title"
    echo
    echo "$what"
    echo
    if [[ $1 == criterion ]]; then
      echo "\`cargo bench --workspace --bench $2 -- --noplot\` (criterion; its comparison with the previous run left out)"
    else
      echo "\`$*\`" | sed "s|$bin/|target/release/|g"
    fi
    echo
    echo '```text'
    "$@" | sed -e 's/[[:space:]]*$//'
    echo '```'
    echo
    echo "($(($(date +%s) - started)) s)"
    echo
  } >>"$body"
}
# A criterion bench: each benchmark's name and time [low estimate high],
# without criterion's comparison with its previous run on this machine.
criterion() {
  cargo bench -q --workspace --bench "$1" -- --noplot $($quick && echo --quick) |
    grep -vE '^ *(change:|No change in performance|Change within noise|Performance has|Found [0-9]+ outliers|[0-9]+ \([0-9.]+%\) (low|high) (mild|severe))|%\]' |
    grep -v '^$'
}

section "CAN driver" \
  "The Damiao codec (encode and decode of every frame kind) and one arm's cycle on the in-memory virtual bus (criterion: time per iteration)." \
  -- criterion driver
section "Four arms at 1 kHz" \
  "One driver thread per bus paced at 1 kHz, each arm simulated on its own virtual bus: CPU per cycle and the cycle latency distribution." \
  -- cargo bench -q --workspace --bench four_arms -- "$secs"
section "Kinematics" \
  "Forward kinematics, the Jacobian and the active-set IK of one arm (criterion: time per iteration)." \
  -- criterion kinematics
section "Robot node" \
  "Leader feedback to follower command in process; across processes CAN-feedback stamp to ArmState received (openarm-node --sim as a child, four arms at 1 kHz); a raw Zenoh ping-pong of the same payload; the node's CPU." \
  -- cargo bench -q --workspace --bench robot_node -- "$secs"
section "Collector" \
  "The episode writer at full load (LZ4 chunks, fsync in the background), the listing of a 1000-episode dataset, and a live recording of the simulated robot." \
  -- "$bin/collector" bench --seconds "$collector_secs"
section "Collector crash loss" \
  "collector record killed at random moments beside a CPU hog on every core; what the recovered file lacks against the bound the collector states." \
  -- "$bin/collector" bench --kills "$kill_runs"
section "Simulated cameras" \
  "The simulated rig's software renderer and JPEG encoder per camera, the followers moving through postures." \
  -- cargo bench -q --workspace --bench sim_camera -- "$frames"
section "Cameras in the lab" \
  "The robot node on simulated arms and the collector recording: without cameras, with the three simulated cameras (640×480, 30 fps), with the camera process at nice 10, with the node's loop under SCHED_FIFO and its memory locked, and with the node pinned to a CPU of its own: the node's loop, the collector's intake, each camera's frames, drops and capture-to-recorder latency, the processes' CPU." \
  -- scripts/camera-bench.sh --release --camera-nice 10 --node-realtime --pin "$secs"
section "LeRobot export" \
  "One episode of the simulated three-camera rig and both followers' states and actions, exported as LeRobot v3.0 (JPEG decode, H.264 encode, parquet)." \
  -- cargo bench -q --workspace --bench export -- "$secs"
section "Console" \
  "Console::apply of the arm streams, and one full egui pass of each tab at 1280×800 (no GPU)." \
  -- cargo bench -q --workspace --bench console
section "Policy node" \
  "policy run against the robot node on simulated arms over Zenoh: observation in to joint command out, the model step, IK per chunk step, the rates it kept." \
  -- cargo bench -q --workspace --bench policy_node -- "$secs"
section "Policy inference" \
  "Observation to action chunk of the shipped reach checkpoint (candle, CPU, one thread)." \
  -- "$bin/policy" bench inference apps/policy/sim/reach --iterations "$((frames * 10))"
section "Policy training" \
  "Optimiser steps per second of the MLP and the full MCF-Proto head at batch 256 (candle, CPU)." \
  -- "$bin/policy" bench train --steps "$((frames / 3))"

{
  echo "# Benchmarks"
  echo
  echo "Written whole by \`scripts/figures.sh\` at commit $commit, $date, on $machine"
  echo "($((($(date +%s) - began) / 60)) min wall). Every figure here is printed by the command above it;"
  echo "rerun the script to refresh this file, do not edit it by hand. The READMEs"
  echo "link here instead of quoting these figures."
  echo
  echo "Success rates of the learned policy are in \`apps/policy/BENCHMARKS.md\`,"
  echo "written by \`policy bench suite\`."
  echo
  cat "$body"
} >"$out"
echo "figures: wrote $out" >&2
if ! $quick; then
  # The READMEs' links say which run they point to.
  mapfile -t readmes < <(git grep -l "Last run: " -- '*README.md')
  sed -i -E "s/Last run: [^,]*, commit [0-9a-z]+\./Last run: $date, commit $commit./" "${readmes[@]}"
  echo "figures: dated the links in ${#readmes[@]} READMEs" >&2
fi
if $policy_suite; then
  suite=(bench suite --out "$(mktemp -d)" --write-benchmarks apps/policy/BENCHMARKS.md)
  $quick && suite=(bench suite --quick --out "$(mktemp -d)")
  echo "figures: policy ${suite[*]}" >&2
  "$bin/policy" "${suite[@]}" >/dev/null
  echo "figures: wrote apps/policy/BENCHMARKS.md" >&2
fi

