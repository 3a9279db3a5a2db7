#!/usr/bin/env bash
# The SocketCAN suite inside the vcan QEMU guest (tests/vcan_vm/vcan-vm.sh):
# the driver's test binary (built here), then `collector replay --can
# --interface` replaying episodes recorded with the shipped binaries (those
# scripts/can-replay-check.sh keeps in target/can-replay-episodes; it runs
# first when they are missing) through Linux vcan into a fresh node. On a
# kernel that has CAN, pass --host to run it here after
# `sudo tests/vcan_vm/setup-vcan-host.sh`.
set -euo pipefail
cd "$(dirname "$0")/.."
where=vm
[[ "${1:-}" == "--host" ]] && where=host
source scripts/lib/test-build.sh
suite=$(cargo test -p openarm_can --features vcan-tests --test arm_socketcan --no-run --message-format=json \
  | grep -o '"executable":"[^"]*arm_socketcan[^"]*"' | tail -n 1 | cut -d'"' -f4)
[[ -x "$suite" ]] || { echo "vcan-tests: could not build the arm_socketcan test binary" >&2; exit 1; }
episodes=$PWD/target/can-replay-episodes
[[ -f $episodes/cli/episode_000000.mcap && -f $episodes/cli/episode_000002.mcap ]] || scripts/can-replay-check.sh
# The mid-teleop episode and the one with a motor fault and its RESET, both
# resumed from their controller snapshots, each on four vcan interfaces the
# driver's tests do not use.
replay=""
for ep in cli/episode_000000 cli/episode_000002; do
  replay+=" && echo 'vcan-tests: collector replay --can --interface vcan12,vcan13,vcan14,vcan15 $ep'"
  replay+=" && $PWD/$bin/collector replay --can --interface vcan12,vcan13,vcan14,vcan15 $episodes/$ep.mcap"
done
run="$suite --test-threads=2$replay"
echo "vcan-tests: running $suite and the vcan replay ($where)"
if [[ $where == host ]]; then
  exec bash -c "$run"
fi
exec tests/vcan_vm/vcan-vm.sh bash -c "$run"
