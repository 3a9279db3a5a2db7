# Sourced by the scripts that start `openarm-camera`: wait_camera LOG PID
# waits (up to 60 s) until the camera process says it publishes (it does
# once both followers' first states arrived), and fails with its log if it
# exits or never says so.
wait_camera() {
  local log=$1 pid=$2
  for _ in $(seq 1 600); do
    grep -q "openarm-camera: publishing" "$log" 2>/dev/null && return 0
    kill -0 "$pid" 2>/dev/null || break
    sleep 0.1
  done
  grep -q "openarm-camera: publishing" "$log" 2>/dev/null && return 0
  echo "openarm-camera did not start publishing:" >&2
  cat "$log" >&2
  return 1
}
