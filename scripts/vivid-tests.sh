#!/usr/bin/env bash
# Build the V4L2 capture tests on the host and run them inside the QEMU
# guest of tests/vcan_vm/vcan-vm.sh, whose kernel loads the `vivid` test
# driver: drivers/openarm_v4l2/tests/vivid.rs (negotiation, kernel stamps,
# drops from sequence numbers) and apps/camera/tests/vivid.rs (a vivid
# camera published over Zenoh). On a machine with vivid loaded
# (`sudo modprobe vivid n_devs=1 node_types=0x1`), pass --host to run them here.
set -euo pipefail
cd "$(dirname "$0")/.."
where=vm
[[ "${1:-}" == "--host" ]] && where=host
test_bin() { # PACKAGE: the path of its `vivid` test binary
  cargo test -p "$1" --features vivid-tests --test vivid --no-run --message-format=json \
    | grep -o '"executable":"[^"]*vivid-[^"]*"' | tail -n 1 | cut -d'"' -f4
}
driver=$(test_bin openarm_v4l2)
app=$(test_bin camera)
for b in "$driver" "$app"; do
  [[ -x "$b" ]] || { echo "vivid-tests: could not build the vivid test binaries" >&2; exit 1; }
done
echo "vivid-tests: running $driver and $app ($where)"
# One test at a time: each opens the one vivid capture node.
run="$driver --test-threads=1 && $app --test-threads=1"
if [[ $where == host ]]; then
  exec bash -c "$run"
fi
exec tests/vcan_vm/vcan-vm.sh bash -c "$run"
