#!/usr/bin/env bash
# The secure lab profile across two network namespaces: the robot PC
# (`openarm-node --sim --secure LAB/node` on quic/10.231.0.1:7447, mutual
# TLS over QUIC) and a lab
# machine (every client, each with its own identity) joined by a veth pair
# on addresses nothing else uses. With mutual TLS and the node's access
# rules:
#   * the collector records an episode (collector role), the console's
#     operator starts it and hands over (operator role), the policy drives
#     the followers until the task is done (policy role), the console
#     connects and sees the node, the collector and the policy (operator);
#   * a viewer's mode request gets no answer and the mode stays autonomous;
#   * a plain TCP client gets no session (no certificate: tested on loopback);
#   * the node's counters: every joint command came from the policy.
# The refusal matrix itself is tested on loopback by
# apps/robot_node/tests/secure.rs. Needs root (ip netns); says SKIP and
# exits 0 where namespaces cannot be made.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/lib/test-build.sh
robot_ns=openarm-sec-robot-$$
lab_ns=openarm-sec-lab-$$
work=$(mktemp -d /tmp/openarm-secure.XXXXXX)
pids=()
cleanup() {
    for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
    wait 2>/dev/null || true
    ip netns del "$robot_ns" 2>/dev/null || true
    ip netns del "$lab_ns" 2>/dev/null || true
    rm -rf "$work"
}
trap cleanup EXIT
fail() {
    echo "secure-netns-check: $*" >&2
    for log in "$work"/*.log; do echo "--- $log" >&2; tail -n 15 "$log" >&2; done
    exit 1
}
if ! command -v ip >/dev/null || ! ip netns add "$robot_ns" 2>/dev/null; then
    echo "secure-netns-check: SKIP: cannot make network namespaces here (needs root and iproute2)" >&2
    exit 0
fi
ip netns add "$lab_ns"
ip link add "vr$$" type veth peer name "vl$$"
ip link set "vr$$" netns "$robot_ns"
ip link set "vl$$" netns "$lab_ns"
ip -n "$robot_ns" addr add 10.231.0.1/24 dev "vr$$"
ip -n "$lab_ns" addr add 10.231.0.2/24 dev "vl$$"
for ns in "$robot_ns" "$lab_ns"; do
    ip -n "$ns" link set lo up
done
ip -n "$robot_ns" link set "vr$$" up
ip -n "$lab_ns" link set "vl$$" up
# Background processes are started with `ip netns exec` directly (it execs
# the program, so $! is the program and the cleanup stops it).
in_lab() { ip netns exec "$lab_ns" "$@"; }

lab=$work/lab
"$bin/openarm-node" secure init "$lab" --node-host 10.231.0.1 >/dev/null
for member in console:operator policy:policy collector:collector viewer:viewer; do
    "$bin/openarm-node" secure issue "$lab" "${member%%:*}" --role "${member##*:}" >/dev/null
done
robot=secure
node=quic/10.231.0.1:7447
# wait_for FILE PATTERN SECS
source scripts/lib/wait-for.sh

ip netns exec "$robot_ns" "$bin/openarm-node" --sim --robot "$robot" --secure "$lab/node" --listen "$node" --stale-motor-ms 250 --sim-motor-timeout-ms 250 \
    --duration-secs 300 --json >"$work/node.json" 2>"$work/node.log" &
pids+=($!)
node_pid=$!
wait_for "$work/node.log" "Ctrl-C to stop" 60
grep -q "secure profile: mutual TLS, access control for 4 members" "$work/node.log" ||
    fail "the node did not say it runs the secure profile"

# No certificate, plain TCP: no session.
if in_lab "$bin/openarm-node" --robot "$robot" request hold --node tcp/10.231.0.1:7447 --timeout-secs 3 \
    >"$work/plain.out" 2>&1; then
    fail "a plain TCP client was answered"
fi

ip netns exec "$lab_ns" "$bin/collector" --secure "$lab/collector" record --robot "$robot" --node "$node" \
    --datasets-dir "$work/datasets" --dataset secure --reset-secs 0 --no-fsync >/dev/null 2>"$work/collector.log" &
pids+=($!)
ip netns exec "$lab_ns" "$bin/policy" --secure "$lab/policy" scene --task reach --robot "$robot" --node "$node" \
    >"$work/scene.out" 2>"$work/scene.log" &
pids+=($!)
RAYON_NUM_THREADS=1 ip netns exec "$lab_ns" "$bin/policy" --secure "$lab/policy" run apps/policy/sim/reach --robot "$robot" \
    --node "$node" >"$work/policy.out" 2>"$work/policy.log" &
pids+=($!)
wait_for "$work/policy.log" "policy: driving" 120

# The operator: an episode, then autonomous (the node refuses while the
# policy's command stream is not live yet: ask again, as an operator would).
in_lab "$bin/collector" --secure "$lab/console" start --task "reach the two targets" --robot "$robot" \
    --node "$node" >/dev/null || fail "the operator could not start an episode"
handed=false
for _ in $(seq 20); do
    if in_lab "$bin/openarm-node" --secure "$lab/console" --robot "$robot" request autonomous --node "$node" \
        --timeout-secs 30 >"$work/request.out" 2>&1; then
        handed=true
        break
    fi
    sleep 0.5
done
$handed || fail "the operator's autonomous request was not accepted: $(cat "$work/request.out")"

# The viewer reads, but its e-stop request never reaches the node.
if in_lab "$bin/openarm-node" --secure "$lab/viewer" --robot "$robot" request estop --node "$node" \
    --timeout-secs 3 >"$work/viewer.out" 2>&1; then
    fail "the viewer's request was answered: $(cat "$work/viewer.out")"
fi
grep -q "no answer" "$work/viewer.out" || fail "the viewer's request: $(cat "$work/viewer.out")"

for _ in $(seq 1200); do
    grep -q "policy scene: task done" "$work/scene.log" && break
    sleep 0.1
done
grep -q "policy scene: task done" "$work/scene.log" || fail "the policy did not do the task in the secure profile"
grep -q "mode estop" "$work/node.log" && fail "the viewer's e-stop reached the node"

# The console, if a display server is here: it sees the node, the
# collector and the policy through the secure profile.
if command -v Xvfb >/dev/null; then
    Xvfb -displayfd 3 -screen 0 1280x800x24 -nolisten tcp 3>"$work/display" 2>"$work/xvfb.log" &
    pids+=($!)
    for _ in $(seq 100); do [[ -s $work/display ]] && break; sleep 0.1; done
    DISPLAY=":$(cat "$work/display")" in_lab "$bin/openarm-console" --secure "$lab/console" --robot "$robot" \
        --node "$node" --screenshot "$work/console.png" --screenshot-after-secs 8 --json \
        >"$work/console.json" 2>"$work/console.log" || fail "the console failed in the secure profile"
    python3 - "$work/console.json" "$work/node.log" <<'EOF' || fail "the console did not see the stack: $(cat "$work/console.json")"
import json, sys
r = json.loads(open(sys.argv[1]).read().strip().splitlines()[-1])
node_log = open(sys.argv[2]).read()
# What reached it through the secure profile: the node's mode and the
# policy's telemetry (liveness at the screenshot's instant depends on the
# machine's load, not on the profile). The mode is autonomous, or hold
# where the node's own command watchdog held after the hand-over (the
# policy process starved on a loaded machine: seen while the console
# starts beside the stack on two cores), which the node's log then names.
held = "autonomous commands for" in node_log and "; holding" in node_log
assert r["telemetry"] == "policy", r
assert r["mode"] == "autonomous" or (r["mode"] == "hold" and held), r
if r["mode"] == "hold":
    print("secure-netns-check: the node's command watchdog held the arms after the hand-over (a loaded machine); the console shows it")
print(f"secure-netns-check: the console saw mode {r['mode']}, policy telemetry; "
      f"live at the screenshot: node {r['node_alive']}, collector {r['collector_alive']}, policy {r['policy_alive']}")
EOF
else
    echo "secure-netns-check: no Xvfb: the console was not started (scripts/setup.sh installs it)" >&2
fi

in_lab "$bin/openarm-node" --secure "$lab/console" --robot "$robot" request hold --node "$node" \
    --timeout-secs 30 >/dev/null || fail "the operator's hold was not accepted"
in_lab "$bin/collector" --secure "$lab/console" stop --robot "$robot" --node "$node" >/dev/null ||
    fail "the operator could not stop the episode"
episode=$work/datasets/secure/episode_000000.mcap
for _ in $(seq 300); do [[ -f $episode ]] && break; sleep 0.1; done
[[ -f $episode ]] || fail "no episode written"
# (Not `collector validate`: it reads the gaps of command_taken, whose seq
# is the cycle a command took effect in, as losses.)
"$bin/collector" info "$episode" >"$work/info.out" || fail "the episode does not open: $(cat "$work/info.out")"
grep -q "arm/right_follower/command_taken" "$work/info.out" ||
    fail "the episode holds no commands the node took: $(cat "$work/info.out")"
kill -TERM "$node_pid"
wait "$node_pid" || true
python3 - "$work/node.json" <<'EOF' || fail "the node's counters: $(tail -n 1 "$work/node.json")"
import json, sys
stopped = [json.loads(l) for l in open(sys.argv[1]) if '"stopped"' in l][-1]
assert stopped["commands_received"] > 100, stopped
assert stopped["commands_refused"] == 0, stopped
print(f"secure-netns-check: node: {stopped['commands_received']} joint commands received (policy only), "
      f"{stopped['mode_requests_received']} mode requests received, {stopped['mode_requests']} handled")
EOF
echo "secure-netns-check: ok (mutual TLS and access rules across namespaces; episode $(basename "$episode") recorded)"
