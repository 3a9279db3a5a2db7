#!/usr/bin/env bash
# Start the robot node on simulated arms, let a Python eclipse-zenoh
# subscriber decode its states with the published schema, then stop the
# node with SIGTERM and require a clean, safe shutdown (exit 0).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/lib/test-build.sh
sock=$(mktemp -u /tmp/openarm-pycheck.XXXXXX.sock)
endpoint="unixsock-stream/$sock"
"$bin/openarm-node" --sim --robot pycheck --listen "$endpoint" --duration-secs 120 &
node=$!
trap 'kill $node 2>/dev/null || true; rm -f "$sock"' EXIT
python3 apps/robot_node/tests/python/zenoh_subscriber_check.py "$endpoint" pycheck
kill -TERM "$node"
wait "$node"
echo "openarm-node: clean shutdown on SIGTERM"
