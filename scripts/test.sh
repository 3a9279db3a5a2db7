#!/usr/bin/env bash
# All tests: the workspace on this machine, the message encoding checked
# by Python's mcap-ros2-support decoder, recorded episodes checked by
# Python's mcap reader, the console in a real window under Xvfb against the
# simulated stack, then the SocketCAN suite inside
# a QEMU guest with a real Linux CAN stack (tests/vcan_vm). Run
# scripts/setup.sh once first.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace
# The wire contract, decoded by an independent implementation.
cargo run -q -p openarm_msgs --example dump_samples | python3 crates/openarm_msgs/tests/check_with_mcap_ros2.py
# The robot node seen by a Python Zenoh subscriber, and a clean SIGTERM shutdown.
scripts/python-zenoh-check.sh
# Episodes recorded (and one killed) with the real binaries, read by Python's mcap.
scripts/collector-python-check.sh
# The console's real window (eframe, OpenGL on Mesa llvmpipe) under Xvfb,
# against the node, the collector and synthetic telemetry: screenshots checked.
shots=$(mktemp -d)
scripts/console-screenshot.sh "$shots"
rm -rf "$shots"
scripts/vcan-tests.sh
