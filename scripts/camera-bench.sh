#!/usr/bin/env bash
# What the simulated cameras cost the lab, measured with the real binaries:
# the robot node on four simulated arms (4 × 1 kHz arm states) and the
# collector recording, first without cameras, then with openarm-camera
# --sim (3 cameras, 640×480, 30 fps). For each run it prints the node's
# loop (cycles per second, overruns, the buses' period p50/p99 from its
# last Health), the collector's intake, and with cameras each camera's
# frames, drops, capture-to-recorder latency and the camera process's CPU.
#
#   scripts/camera-bench.sh [--release] [--camera-nice N] [--node-realtime] [--pin] [SECS]
#                                                       (default 20 s per run)
#
# --release builds and runs optimised binaries (minutes the first time);
# without it the test build's binaries run (the renderer and JPEG crates
# are optimised there too). Figures go to stdout with the commit, date and
# machine. Each option adds a run with the three cameras:
#   --camera-nice N   the camera process at nice N (the node at 0);
#   --node-realtime   the node's control loop under SCHED_FIFO 50 with its
#                     memory locked (--realtime-priority 50 --lock-memory;
#                     the node says so in its log when the OS refuses);
#   --pin             the node on the last CPU, the camera process and the
#                     collector on the others (taskset), both at nice 0.
set -euo pipefail
cd "$(dirname "$0")/.."
secs=20
release=false
nice_level=
expect_nice=false
node_realtime=false
pin=false
for arg in "$@"; do
  if $expect_nice; then nice_level=$arg; expect_nice=false; continue; fi
  case "$arg" in
    --release) release=true ;;
    --camera-nice) expect_nice=true ;;
    --node-realtime) node_realtime=true ;;
    --pin) pin=true ;;
    -h | --help) sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *[!0-9]* | "") echo "camera-bench: unknown argument '$arg' (--release, --camera-nice N, --node-realtime, --pin, SECS; --help)" >&2; exit 2 ;;
    *) secs=$arg ;;
  esac
done
if $release; then
  # The workspace's bins in the bench profile, as scripts/figures.sh builds
  # them (one build for both; a per-package build resolves other features).
  cargo build -q --profile bench --workspace --bins
  bin=${CARGO_TARGET_DIR:-target}/release
  build=release
else
  source scripts/lib/test-build.sh
  build="test build (debug, renderer/JPEG/kinematics crates optimised)"
fi
# $work, $pids and their cleanup (the bench starts its processes itself).
source scripts/lib/sim-session.sh
ticks=$(getconf CLK_TCK)
cpu_secs() { # utime + stime of a live process, s
  awk -v t="$ticks" '{ printf "%.2f", ($14 + $15) / t }' "/proc/$1/stat"
}
echo "camera-bench: $(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':!*.md' || echo ' (modified)'), $(date -u +%Y-%m-%d), $(grep -m1 'model name' /proc/cpuinfo | sed 's/.*: //'), $(nproc) cores, $build, $secs s per run"
$expect_nice && { echo "camera-bench: --camera-nice needs a niceness (e.g. 10)" >&2; exit 2; }
if $pin && (($(nproc) < 2)); then
  echo "camera-bench: --pin needs at least 2 CPUs (this machine has $(nproc))" >&2
  exit 2
fi
# Each run: cameras, the camera process's niceness, how the node runs
# (plain, realtime, pinned).
runs=("0 0 plain" "3 0 plain")
[[ -n $nice_level ]] && runs+=("3 $nice_level plain")
$node_realtime && runs+=("3 0 realtime")
$pin && runs+=("3 0 pinned")
last_cpu=$(($(nproc) - 1))
others_cpus=$( ((last_cpu == 1)) && echo 0 || echo "0-$((last_cpu - 1))")
for spec in "${runs[@]}"; do
  read -r cameras niceness node_mode <<<"$spec"
  run="$work/run$cameras-$niceness-$node_mode"
  mkdir -p "$run"
  endpoint="unixsock-stream/$run/node.sock"
  node_cmd=("$bin/openarm-node" --sim --robot bench --listen "$endpoint" --stale-motor-ms 250 --sim-motor-timeout-ms 250 \
    --duration-secs $((secs + 60)))
  others=()
  case $node_mode in
    realtime) node_cmd+=(--realtime-priority 50 --lock-memory) ;;
    pinned)
      node_cmd=(taskset -c "$last_cpu" "${node_cmd[@]}")
      others=(taskset -c "$others_cpus")
      ;;
  esac
  "${node_cmd[@]}" 2>"$run/node.log" &
  node=$!
  pids+=($node)
  camera=
  if ((cameras > 0)); then
    "${others[@]}" nice -n "$niceness" "$bin/openarm-camera" --sim --robot bench --node "$endpoint" 2>"$run/camera.log" &
    camera=$!
    pids+=($camera)
    wait_camera "$run/camera.log" "$camera"
    cam_cpu0=$(cpu_secs "$camera")
  fi
  node_cpu0=$(cpu_secs "$node")
  t0=$(date +%s.%N)
  "${others[@]}" "$bin/collector" record --robot bench --node "$endpoint" --datasets-dir "$run" --dataset b --reset-secs 0 \
    --no-fsync --start "camera bench" --duration-secs "$secs" >"$run/collector.log" 2>&1
  # CPU over the wall time between the two samples (the recording and the
  # collector's start and stop), not over SECS.
  elapsed=$(awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN { printf "%.3f", b - a }')
  node_cpu=$(awk -v a="$node_cpu0" -v b="$(cpu_secs "$node")" -v s="$elapsed" 'BEGIN { printf "%.0f", (b - a) / s * 100 }')
  if [[ -n $camera ]]; then
    cam_cpu=$(awk -v a="$cam_cpu0" -v b="$(cpu_secs "$camera")" -v s="$elapsed" 'BEGIN { printf "%.0f", (b - a) / s * 100 }')
    kill -TERM "$camera"
    wait "$camera" || true
  fi
  kill -TERM "$node"
  wait "$node" || true
  echo
  case $node_mode in
    realtime) how=", the node's loop under SCHED_FIFO 50, memory locked" ;;
    pinned) how=", the node on CPU $last_cpu, the camera process and the collector on CPU $others_cpus" ;;
    *) how= ;;
  esac
  echo "== $cameras cameras$( ((cameras > 0)) && echo ", camera process at nice $niceness")$how =="
  # The node says when the OS refused real-time scheduling or locked memory.
  [[ $node_mode == realtime ]] && grep -E -- '--realtime-priority [0-9]+: |--lock-memory: ' "$run/node.log" | head -n 3 || true
  python3 - "$run/b/episode_000000.mcap" "$secs" <<'PY'
import sys
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
path, secs = sys.argv[1], float(sys.argv[2])
health = None
counts = {}
with open(path, "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for schema, channel, message, ros in reader.iter_decoded_messages():
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        if schema.name == "openarm_msgs/msg/Health":
            health = ros
arm = [n for t, n in counts.items() if "/arm/" in t and t.endswith("/state")]
print(f"recorded: {sum(counts.values())} messages, arm states {min(arm)}..{max(arm)} per arm "
      f"({min(arm) / secs:.0f}..{max(arm) / secs:.0f} Hz)")
if health is not None:
    for b in health.buses:
        print(f"  bus {b.arm:<15} period p50 {b.period_p50_us:7.1f} us  p99 {b.period_p99_us:7.1f} us  "
              f"max {b.period_max_us:8.1f} us  overruns {b.overruns}")
PY
  sed -n 's/^openarm-node: in all: /node: /p' "$run/node.log"
  echo "node process CPU: $node_cpu % of one core"
  if [[ -n $camera ]]; then
    sed -n 's/^openarm-camera: in all: /camera /p' "$run/camera.log"
    echo "camera process CPU: $cam_cpu % of one core"
    "$bin/collector" info "$run/b/episode_000000.mcap" | sed -n '/^cameras/,$p'
  fi
done
