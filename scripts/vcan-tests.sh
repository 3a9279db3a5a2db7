#!/usr/bin/env bash
# Build the SocketCAN test binary on the host and run it inside the vcan
# QEMU guest (tests/vcan_vm/vcan-vm.sh). On a kernel that has CAN, pass
# --host to run it here after `sudo tests/vcan_vm/setup-vcan-host.sh`.
set -euo pipefail
cd "$(dirname "$0")/.."
where=vm
[[ "${1:-}" == "--host" ]] && where=host
bin=$(cargo test -p openarm_can --features vcan-tests --test arm_socketcan --no-run --message-format=json \
  | grep -o '"executable":"[^"]*arm_socketcan[^"]*"' | tail -n 1 | cut -d'"' -f4)
[[ -x "$bin" ]] || { echo "vcan-tests: could not build the arm_socketcan test binary" >&2; exit 1; }
echo "vcan-tests: running $bin ($where)"
if [[ $where == host ]]; then
  exec "$bin" --test-threads=2
fi
exec tests/vcan_vm/vcan-vm.sh "$bin" --test-threads=2
