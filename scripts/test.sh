#!/usr/bin/env bash
# All tests: the workspace on this machine, then the SocketCAN suite inside
# a QEMU guest with a real Linux CAN stack (tests/vcan_vm). Run
# scripts/setup.sh once first.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace
scripts/vcan-tests.sh
