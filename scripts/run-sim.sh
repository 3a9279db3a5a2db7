#!/usr/bin/env bash
# The whole stack on one machine, simulated: the robot node on four
# simulated arms (a scripted operator moves the leaders), the collector
# recording into datasets/sim/, a tracker stand-in publishing the task
# suite's reach scene (`policy scene`), the shipped MCF-Proto policy
# (apps/policy/sim/reach, `policy run`), the simulated cameras (a scene
# camera and a wrist camera per follower, `openarm-camera --sim`, at 15 fps
# and niced so the two-core machines this runs on keep up; the collector records
# them, the console's Cameras tab shows them), and the operator console. Press
# Teleop to follow the leaders; press Autonomous and the policy brings the
# followers to its start posture, then reaches the two targets (the
# `policy scene` line says "task done"); the Policy tab shows that
# policy's live frame axes and prototype gates. Press Hold to take back.
# Close the console (or Ctrl-C) and everything stops; the node disables
# the arms on the way out.
#
#   scripts/run-sim.sh                    # everything, on tcp/127.0.0.1:7447
#   scripts/run-sim.sh --synthetic-policy # made-up policy telemetry instead
#                                         # of a policy (marked SYNTHETIC)
#
# Without a display (no DISPLAY / WAYLAND_DISPLAY) the console cannot open:
# the rest runs headless until Ctrl-C, and scripts/console-screenshot.sh
# shows what the console would.
set -euo pipefail
cd "$(dirname "$0")/.."
synthetic=false
case "${1:-}" in
  "") ;;
  --synthetic-policy) synthetic=true ;;
  -h | --help) sed -n '2,/^set -euo/p' "$0" | sed '$d'; exit 0 ;;
  *) echo "run-sim: unknown option $1 (--synthetic-policy or nothing; --help)" >&2; exit 2 ;;
esac
# One build serves this command and scripts/test.sh: the binaries of the
# test build (`cargo test --workspace --no-run`, the dev profile with the
# control loop's crates optimised: Cargo.toml). `cargo build -p ... --bins`
# would resolve other features and compile zenoh, eframe and candle again.
echo "run-sim: building the workspace as scripts/test.sh does (the first build takes minutes; then nothing)"
source scripts/lib/test-build.sh
pids=()
cleanup() {
  # SIGTERM: the node and the collector shut down safely on it, like on Ctrl-C.
  for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
}
trap cleanup EXIT
trap 'exit 130' INT TERM
# Simulated motors answer from threads that share this machine with the
# console's software renderer: a late answer is not a silent motor, so a
# motor counts as stale after 250 ms here (the shipped 20 ms is for real
# motors; see openarm-node --help).
# The control loop under SCHED_FIFO where this user may have it (root,
# CAP_SYS_NICE or an rtprio limit): the whole stack shares the cores, and
# under ordinary scheduling the loop overruns far more often (see
# apps/robot_node/README.md; the niced cameras then drop a few frames,
# each counted). A short run of the node says whether it may.
node_rt=()
probe_sock=$(mktemp -u /tmp/openarm-rt-probe-XXXXXX.sock)
if "$bin/openarm-node" --sim --no-operator --robot rt_probe --listen "unixsock-stream/$probe_sock" \
  --duration-secs 0.1 --realtime-priority 50 >/dev/null 2>&1; then
  node_rt=(--realtime-priority 50)
  echo "run-sim: the node's control loop runs under SCHED_FIFO (--realtime-priority 50)"
else
  echo "run-sim: the node's control loop runs with ordinary scheduling (SCHED_FIFO is not allowed here; openarm-node --help, --realtime-priority)"
fi
"$bin/openarm-node" --sim --stale-motor-ms 250 --sim-motor-timeout-ms 250 "${node_rt[@]}" &
pids+=($!)
"$bin/collector" record --dataset sim &
pids+=($!)
# Niced: on a shared machine the cameras yield to the node and the policy
# (scripts/camera-bench.sh measures what they cost the node's loop).
nice -n 10 "$bin/openarm-camera" --sim --rate-hz 15 &
pids+=($!)
if $synthetic; then
  "$bin/openarm-console" synthetic-telemetry 2>/dev/null &
  pids+=($!)
else
  "$bin/policy" scene --task reach &
  pids+=($!)
  "$bin/policy" run apps/policy/sim/reach &
  pids+=($!)
fi
if [[ -z ${DISPLAY:-} && -z ${WAYLAND_DISPLAY:-} ]]; then
  echo "run-sim: no display (DISPLAY is not set): running without the console; Ctrl-C stops" >&2
  echo "run-sim: from another terminal: cargo run -p robot_node --bin openarm-node -- request autonomous" >&2
  wait "${pids[0]}"
else
  "$bin/openarm-console"
fi
