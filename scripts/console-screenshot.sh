#!/usr/bin/env bash
# The console in a real window (Xvfb, OpenGL through Mesa llvmpipe) against
# the simulated stack of scripts/run-sim.sh: the robot node on simulated
# arms, the collector recording an episode, the tracker stand-in (`policy
# scene --task reach`) and the shipped policy (`policy run
# apps/policy/sim/reach`) in autonomous mode, and for the Cameras tab's
# shot the simulated cameras (`openarm-camera --sim`, at 5 fps and niced
# here: a software renderer shares the two cores). Once the tracker says the task is done it saves a PNG of the
# Arms tab, the Cameras tab and the Policy tab (that policy's live frame
# axes and gates), and checks that the console saw every process, all four
# arms and autonomous mode, and on the Cameras tab all three cameras live.
#
#   scripts/console-screenshot.sh [OUT_DIR]     (default docs/console)
#
# Needs: xvfb, libgl1-mesa-dri, libegl-mesa0, libxkbcommon-x11-0 (scripts/setup.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-docs/console}
mkdir -p "$out"
command -v Xvfb >/dev/null || { echo "console-screenshot: Xvfb is missing: run scripts/setup.sh" >&2; exit 1; }
source scripts/lib/test-build.sh
source scripts/lib/wait-camera.sh
tmp=$(mktemp -d)
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
  rm -rf "$tmp"
}
trap cleanup EXIT
# Xvfb picks a free display and writes its number once it accepts clients.
Xvfb -displayfd 3 -screen 0 1280x800x24 -nolisten tcp 3>"$tmp/display" 2>"$tmp/xvfb.log" &
pids+=($!)
for _ in $(seq 100); do [[ -s $tmp/display ]] && break; sleep 0.1; done
[[ -s $tmp/display ]] || { echo "console-screenshot: Xvfb did not start:" >&2; cat "$tmp/xvfb.log" >&2; exit 1; }
export DISPLAY=":$(cat "$tmp/display")"
unset WAYLAND_DISPLAY
robot=console_demo
node="unixsock-stream/$tmp/node.sock"
# The simulated motors answer from threads of a process that shares the
# machine (CI: two cores) with a software renderer: a scheduling gap of
# 20 ms is not a silent motor, yet with the shipped stale_motor_ms (20) it
# sent the node to hold in three CI runs ("right_leader: j1 (0x01): no
# answer (stale)"). Here a motor is stale after 250 ms, as in run-sim.sh and
# the policy's whole-loop test; stale detection has tests of its own.
"$bin/openarm-node" --sim --stale-motor-ms 250 --sim-motor-timeout-ms 250 --robot "$robot" --listen "$node" >"$tmp/node.log" 2>&1 &
pids+=($!)
"$bin/collector" record --dataset demo --datasets-dir "$tmp/datasets" --robot "$robot" --node "$node" \
  --no-fsync >"$tmp/collector.log" 2>&1 &
pids+=($!)
"$bin/policy" scene --task reach --robot "$robot" --node "$node" >"$tmp/scene.log" 2>&1 &
pids+=($!)
RAYON_NUM_THREADS=1 "$bin/policy" run apps/policy/sim/reach --robot "$robot" --node "$node" >"$tmp/policy.log" 2>&1 &
pids+=($!)
for _ in $(seq 600); do grep -q "policy: driving" "$tmp/policy.log" && break; sleep 0.1; done
grep -q "policy: driving" "$tmp/policy.log" || { echo "console-screenshot: the policy did not start:" >&2; cat "$tmp/policy.log" >&2; exit 1; }
# Ask for autonomous; the node refuses while a follower's command stream is
# not live (a starved policy process: "autonomous needs a live command
# stream"). Ask again, as an operator would, and name every refusal.
hand_over() {
  local answer
  for _ in $(seq 20); do
    if answer=$("$bin/openarm-node" --robot "$robot" request autonomous --node "$node" --timeout-secs 60); then
      return 0
    fi
    echo "console-screenshot: autonomous: ${answer:-no answer}; asking again" >&2
    sleep 0.5
  done
  echo "console-screenshot: the node refused autonomous 20 times" >&2
  return 1
}
"$bin/collector" start --task "reach the two targets" --operator demo --robot "$robot" --node "$node" >/dev/null
# Autonomous: the policy approaches its start posture, then reaches. A
# starved policy process can trip the node's 50 ms command watchdog (the
# node holds, and says so): hand over again, as an operator would.
hand_over
for _ in $(seq 900); do
  grep -q "policy scene: task done" "$tmp/scene.log" && break
  if grep "openarm-node: mode" "$tmp/node.log" | tail -n 1 | grep -q "older than"; then
    echo "console-screenshot: the watchdog held the arms; handing over again" >&2
    hand_over
  fi
  sleep 0.1
done
grep -q "policy scene: task done" "$tmp/scene.log" || {
  echo "console-screenshot: the policy did not do the task in 90 s:" >&2
  cat "$tmp/scene.log" "$tmp/policy.log" >&2
  exit 1
}
status=0
for tab in arms cameras policy; do
  # The policy holds the reached targets; a starved moment of it can still
  # trip the watchdog: hand over again before the shot, as an operator would.
  if grep "openarm-node: mode" "$tmp/node.log" | tail -n 1 | grep -q "older than"; then
    echo "console-screenshot: the watchdog held the arms; handing over again" >&2
    hand_over
  fi
  camera=
  if [[ $tab == cameras ]]; then
    # The cameras run for this shot only, niced: on two cores they yield to
    # the node and the policy (a late frame is counted as dropped; a late
    # command holds the arms), and the other shots keep the load they had.
    nice -n 10 "$bin/openarm-camera" --sim --rate-hz 5 --robot "$robot" --node "$node" >"$tmp/camera.log" 2>&1 &
    camera=$!
    pids+=($camera)
    wait_camera "$tmp/camera.log" "$camera"
  fi
  # The console's --json result of a shot: what it saw, as fields.
  shoot() {
    "$bin/openarm-console" --json --robot "$robot" --node "$node" --fresh --tab "$tab" \
      --screenshot "$out/$tab.png" --screenshot-after-secs 6
  }
  # What a shot did not see (nothing: all there), one line each.
  missing() {
    python3 -c '
import json, sys
try:
    v = json.loads(sys.argv[1])
except ValueError:
    print(f"no JSON result from the console: {sys.argv[1]!r}")
    sys.exit()
wants = {"node_alive": True, "collector_alive": True, "policy_alive": True,
         "telemetry": "policy", "mode": "autonomous"}
for key, want in wants.items():
    if v.get(key) != want:
        print(f"{key} = {v.get(key)!r}, not {want!r}")
live = {"arms_live": 4}
if sys.argv[2] == "cameras":
    live["cameras_live"] = 3
for key, want in live.items():
    if v.get(key) != want:
        print(f"{key} = {v.get(key)!r}, not {want}")
' "$1" "$tab"
  }
  line=$(shoot)
  echo "$line"
  # The cameras run niced at 5 fps on a saturated machine: one of them can
  # go a second without a frame (the card then says "silent"). Shoot the
  # Cameras tab again, twice at most, for a moment with all three live.
  for _ in 1 2; do
    [[ $tab == cameras && -n $(missing "$line") ]] || break
    echo "console-screenshot: not every camera was live in the shot; taking it again" >&2
    line=$(shoot)
    echo "$line"
  done
  gaps=$(missing "$line")
  if [[ -n $gaps ]]; then
    echo "console-screenshot: the $tab screenshot did not see:" >&2
    echo "$gaps" >&2
    status=1
  fi
  if [[ -n $camera ]]; then
    kill -TERM "$camera" 2>/dev/null || true
    wait "$camera" 2>/dev/null || true
  fi
done
# The node logs every change of mode with its reason: say it if it left autonomous.
if grep "openarm-node: mode" "$tmp/node.log" | tail -n 1 | grep -qv "mode autonomous"; then
  echo "console-screenshot: warning: the node left autonomous:" >&2
  grep "openarm-node: mode" "$tmp/node.log" >&2
fi
if ((status != 0)); then
  echo "console-screenshot: the node's log (last 20 lines):" >&2
  tail -n 20 "$tmp/node.log" >&2
  echo "console-screenshot: the cameras' log:" >&2
  tail -n 20 "$tmp/camera.log" >&2
fi
# Independent check of the files: PNG signature and size from the header.
python3 - "$out/arms.png" "$out/cameras.png" "$out/policy.png" <<'PY'
import struct, sys, zlib
for path in sys.argv[1:]:
    data = open(path, "rb").read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path}: not a PNG"
    w, h = struct.unpack(">II", data[16:24])
    assert (w, h) == (1280, 800), f"{path}: {w}x{h}, want 1280x800"
    # Decode the pixels: a blank window would be one colour.
    pos, idat = 8, b""
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        if kind == b"IDAT":
            idat += data[pos + 8:pos + 8 + n]
        pos += 12 + n
    raw = zlib.decompress(idat)
    colours = len(set(raw[i:i + 4] for i in range(1, len(raw), 4 * 97)))
    assert colours > 20, f"{path}: only {colours} colours: is the window blank?"
    print(f"{path}: {w}x{h}, {colours} sampled colours")
PY
exit $status
