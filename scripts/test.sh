#!/usr/bin/env bash
# All tests: the workspace on this machine, the message encoding checked
# by Python's mcap-ros2-support decoder, recorded episodes (with and without
# cameras) checked by Python's mcap reader and Pillow, their LeRobot v3.0
# export checked by pyarrow, datasets and PyAV, the console in a real window under Xvfb against the
# simulated stack, sessions recorded with the binaries replayed on virtual
# CAN, then the SocketCAN suite (with a replay through Linux vcan) and the
# V4L2 capture tests inside a QEMU guest with a real Linux CAN stack and the
# vivid camera driver (tests/vcan_vm). Run
# scripts/setup.sh once first.
#
# --under-load: the workspace tests run with a CPU hog on every core beside
# them (stress-ng --cpu $(nproc), at the tests' own priority; the build
# comes first, unloaded); the rest runs as usual. CI runs this once.
set -euo pipefail
cd "$(dirname "$0")/.."
under_load=false
for arg in "$@"; do
  case "$arg" in
    --under-load) under_load=true ;;
    -h|--help) sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) echo "test.sh: unknown argument '$arg' (try --help)" >&2; exit 2 ;;
  esac
done
if $under_load; then
  command -v stress-ng >/dev/null || { echo "test.sh: --under-load needs stress-ng: run scripts/setup.sh" >&2; exit 1; }
  cargo test --workspace --no-run
  stress-ng --cpu "$(nproc)" --timeout 0 >/dev/null 2>&1 &
  hog=$!
  trap 'kill "$hog" 2>/dev/null || true' EXIT
  echo "test.sh: cargo test --workspace with stress-ng --cpu $(nproc) beside it"
  # Every test binary runs even after one fails: a red run names all its
  # failures at once (still red, at the end).
  cargo test --workspace --no-fail-fast
  kill "$hog" 2>/dev/null || true
  wait "$hog" 2>/dev/null || true
  trap - EXIT
else
  cargo test --workspace --no-fail-fast
fi
# The wire contract, decoded by an independent implementation.
cargo run -q -p openarm_msgs --example dump_samples | python3 crates/openarm_msgs/tests/check_with_mcap_ros2.py
# The robot node seen by a Python Zenoh subscriber, and a clean SIGTERM shutdown.
scripts/python-zenoh-check.sh
# Episodes recorded (and one killed) with the real binaries, read by Python's mcap.
scripts/collector-python-check.sh
# A session with three simulated cameras recorded with the real binaries:
# every image decoded by Pillow, every frame accounted for.
scripts/camera-python-check.sh
# That session exported as a LeRobot v3.0 dataset, read by pyarrow, pandas,
# Hugging Face datasets and PyAV, and compared with the source episodes.
scripts/lerobot-export-check.sh
# Sessions recorded with the shipped binaries (an episode started mid-teleop,
# one across a mode change, one with a motor fault and its RESET) replayed
# bit for bit with `collector replay --can`; the episodes stay in
# target/can-replay-episodes for the vcan replay below.
scripts/can-replay-check.sh
# The secure lab profile across two network namespaces: mutual TLS over
# QUIC and the node's access rules, with the node, the collector, the
# policy and the console each holding its own certificate.
scripts/secure-netns-check.sh
# The console's real window (eframe, OpenGL on Mesa llvmpipe) under Xvfb,
# against the node, the collector and synthetic telemetry: screenshots checked.
shots=$(mktemp -d)
scripts/console-screenshot.sh "$shots"
rm -rf "$shots"
# The SocketCAN suite and `collector replay --can --interface` over Linux vcan.
scripts/vcan-tests.sh
# The V4L2 capture tests on the kernel's vivid driver, in the same guest.
scripts/vivid-tests.sh
