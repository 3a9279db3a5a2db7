#!/usr/bin/env bash
# Record episodes from the robot node on simulated arms with the real
# binaries, kill -9 one collector mid-episode, and check the files with
# Python's mcap and mcap-ros2-support (apps/collector/tests/check_episodes.py).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/lib/test-build.sh
work=$(mktemp -d /tmp/openarm-collector-check.XXXXXX)
endpoint="unixsock-stream/$work/node.sock"
"$bin/openarm-node" --sim --robot pyrec --listen "$endpoint" --duration-secs 300 2>"$work/node.log" &
node=$!
collector_pid=
cleanup() {
    [ -n "$collector_pid" ] && kill -9 "$collector_pid" 2>/dev/null || true
    kill "$node" 2>/dev/null || true
    wait "$node" 2>/dev/null || true
    rm -rf "$work"
}
trap cleanup EXIT
rec=("$bin/collector" record --robot pyrec --node "$endpoint" --datasets-dir "$work" --dataset py --reset-secs 0)
# A finished episode: the collector finishes it when its time is up.
"${rec[@]}" --start "pick and place" --duration-secs 4
# A killed one: kill -9 once it has recorded for a while.
"${rec[@]}" --start "killed" 2>"$work/killed.log" &
collector_pid=$!
for _ in $(seq 1 300); do
    grep -q "episode 1 started" "$work/killed.log" 2>/dev/null && break
    sleep 0.1
done
grep -q "episode 1 started" "$work/killed.log" || { cat "$work/killed.log"; exit 1; }
sleep 2.5 # the kill lands mid-chunk: the test's input, not a wait for an event
kill -9 "$collector_pid"
wait "$collector_pid" 2>/dev/null || true
collector_pid=
# The node's own count of the snapshots it could not publish (a starved
# machine): the only sequence gaps the recorded streams may have.
kill -TERM "$node"
wait "$node" || { cat "$work/node.log"; exit 1; }
dropped=$(sed -n 's/^openarm-node: in all: .* cycles, .* overruns, \([0-9]*\) snapshots dropped.*/\1/p' "$work/node.log")
[ -n "$dropped" ] || { echo "no final counters in the node's log"; cat "$work/node.log"; exit 1; }
python3 apps/collector/tests/check_episodes.py \
    "$work/py/episode_000000.mcap" "$work/py/episode_000001.mcap.part" "$bin/collector" "$work" "$dropped"
"$bin/collector" validate "$work/py/episode_000000.mcap"
