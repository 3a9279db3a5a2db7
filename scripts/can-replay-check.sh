#!/usr/bin/env bash
# Sessions recorded with the shipped binaries (openarm-node --sim and
# collector record) replay bit for bit with `collector replay --can`:
#   first/0  `collector record --start` started before the node (it opens
#            the episode as soon as the node answers);
#   cli/0    started with `collector start` mid-teleop;
#   cli/1    spans a mode change (teleop, hold, teleop);
#   cli/2    holds a motor fault (the node's --sim-fault drill), the hold
#            it causes, a RESET (clear-error + enable on the bus) and teleop.
# Every episode but the first starts mid-session, so its replay resumes a
# fresh node from the controller snapshot the collector recorded. The
# console starts episodes with the same command `collector start` sends.
# The episodes are kept in target/can-replay-episodes for the SocketCAN
# replay of the VM suite (scripts/vcan-tests.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/lib/test-build.sh
# $work (removed on exit) and $pids (stopped on exit).
source scripts/lib/sim-session.sh
robot=rp
node="unixsock-stream/$work/node.sock"
fail() {
    echo "can-replay-check: $*" >&2
    for log in "$work"/*.log; do echo "--- $log" >&2; tail -n 15 "$log" >&2; done
    exit 1
}
# wait_for FILE PATTERN SECS
source scripts/lib/wait-for.sh
# Wait until FILE has at least N lines matching PATTERN.
wait_count() {
    local file=$1 pattern=$2 n=$3
    for _ in $(seq 600); do
        (( $(grep -c "$pattern" "$file" 2>/dev/null || true) >= n )) && return 0
        sleep 0.1
    done
    fail "fewer than $n \"$pattern\" in $(basename "$file") within 60 s"
}
# Ask for a mode until the node accepts (a follower's fault clears a cycle
# after the RESET; a loaded machine may need a second try).
request() {
    local answer
    for _ in $(seq 20); do
        if answer=$("$bin/openarm-node" --robot "$robot" request "$1" --node "$node" --timeout-secs 30); then
            return 0
        fi
        echo "can-replay-check: $1: ${answer:-no answer}; asking again" >&2
        sleep 0.5
    done
    fail "the node refused $1 20 times"
}
control() {
    local out
    out=$("$bin/collector" "$@" --robot "$robot" --node "$node") || fail "collector $1: $out"
}
# Seconds of recording inside an episode: the test's input, not a wait for an event.
record_for() { sleep "$1"; }

# The issue's commands: the collector first, told to start an episode.
"$bin/collector" record --robot "$robot" --node "$node" --datasets-dir "$work" --dataset first \
    --start "replay test" --duration-secs 3 --no-fsync 2>"$work/first.log" &
first=$!
pids+=($first)
"$bin/openarm-node" --sim --robot "$robot" --listen "$node" --stale-motor-ms 250 --sim-motor-timeout-ms 250 \
    --sim-fault right_follower:j4:over-current@30 --duration-secs 120 2>"$work/node.log" &
pids+=($!)
wait_for "$work/node.log" "Ctrl-C to stop" 60
node_started=$SECONDS
# Two collectors of one robot would both answer episode commands: the
# second starts once the first is done.
wait "$first" || fail "collector record --start failed"
"$bin/collector" record --robot "$robot" --node "$node" --datasets-dir "$work" --dataset cli \
    --reset-secs 0 --no-fsync 2>"$work/cli.log" &
pids+=($!)
request teleop
wait_count "$work/node.log" "mode teleop:" 1
# Mid-teleop.
control start --task "mid-teleop"
record_for 1
control stop
# Across a mode change.
control start --task "mode change"
record_for 1
request hold
record_for 1
request teleop
wait_count "$work/node.log" "mode teleop:" 2
record_for 1
control stop
# A fault and its RESET. The drill fires 30 s after the loop started: the
# episode starts a few seconds before it (not earlier, to keep it short).
grep -q "fault drill" "$work/node.log" && fail "the fault drill fired before its episode started: the machine is too slow for this script's timeline"
wait_s=$((node_started + 26 - SECONDS))
((wait_s > 0)) && sleep "$wait_s" # the schedule of the drill, not a wait for an event
control start --task "fault and reset"
wait_for "$work/node.log" "mode hold: right_follower: .*over-current" 60
request reset
request teleop
record_for 1
control stop
for ep in first/episode_000000 cli/episode_000000 cli/episode_000001 cli/episode_000002; do
    out=$("$bin/collector" replay --can "$work/$ep.mcap") || { echo "$out" >&2; fail "$ep does not replay exactly"; }
    requests=$(sed -n 's/.* \([0-9]*\) mode requests and .*/\1/p' <<<"$out")
    [[ -n $requests ]] || { echo "$out" >&2; fail "$ep: the replay's report does not say how many mode requests it applied"; }
    snapshots=$("$bin/collector" info "$work/$ep.mcap" | grep -c "node/controller_snapshot" || true)
    echo "can-replay-check: $ep: $(head -n 1 <<<"$out"); controller snapshot recorded: $snapshots; $(tail -n 1 <<<"$out")"
    case $ep in
        cli/*) [[ $snapshots -ge 1 ]] || fail "$ep: no controller snapshot recorded" ;;
    esac
    case $ep in
        cli/episode_000001) [[ $requests -ge 2 ]] || fail "$ep: $requests mode requests replayed, want the hold and the teleop" ;;
        cli/episode_000002) [[ $requests -ge 2 ]] || fail "$ep: $requests mode requests replayed, want the reset and the teleop" ;;
    esac
done
# Kept for the SocketCAN replay in the VM suite (scripts/vcan-tests.sh).
keep=target/can-replay-episodes
rm -rf "$keep"
mkdir -p "$keep"
cp -r "$work/first" "$work/cli" "$keep/"
echo "can-replay-check: every episode replays bit for bit (kept in $keep)"
