# Sourced by the check scripts that record a simulated session with
# cameras (needs $bin). Sourcing it makes $work (a fresh folder, removed
# on exit) and $pids (stopped with SIGTERM on exit); start_sim_cameras
# ROBOT then starts `openarm-node --sim` (scripted operator) and
# `openarm-camera --sim` (the shipped three-camera rig) on a Unix socket in
# $work, waits until the cameras publish, and sets $endpoint.
source scripts/lib/wait-camera.sh
work=$(mktemp -d "/tmp/openarm-$(basename "$0" .sh).XXXXXX")
pids=()
sim_session_cleanup() {
    for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
    wait 2>/dev/null || true
    rm -rf "$work"
}
trap sim_session_cleanup EXIT
start_sim_cameras() {
    local robot=$1 camera
    endpoint="unixsock-stream/$work/node.sock"
    "$bin/openarm-node" --sim --robot "$robot" --listen "$endpoint" --stale-motor-ms 250 --sim-motor-timeout-ms 250 --duration-secs 300 \
        2>"$work/node.log" &
    pids+=($!)
    "$bin/openarm-camera" --sim --robot "$robot" --node "$endpoint" 2>"$work/camera.log" &
    camera=$!
    pids+=($camera)
    wait_camera "$work/camera.log" "$camera"
}
# Stop the session's processes now (the recording is done: what follows
# gets the CPU back).
stop_sim() {
    for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
    wait 2>/dev/null || true
    pids=()
}
