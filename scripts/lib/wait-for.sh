# Sourced by the check scripts (which define `fail MESSAGE`): wait_for FILE
# PATTERN SECS waits until FILE has a line matching PATTERN, polling the
# log a process writes (the event), at most SECS seconds.
wait_for() {
    local file=$1 pattern=$2 secs=$3
    for _ in $(seq $((secs * 10))); do
        grep -q "$pattern" "$file" 2>/dev/null && return 0
        sleep 0.1
    done
    fail "no \"$pattern\" in $(basename "$file") within $secs s"
}
