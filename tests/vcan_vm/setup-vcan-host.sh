#!/usr/bin/env bash
# On a Linux host whose kernel has CAN: create the interfaces the SocketCAN
# tests expect (vcan0..vcan15 with CAN-FD MTU, vcanc0 classic). Needs root.
set -euo pipefail
modprobe vcan
for i in $(seq 0 15); do
  ip link show "vcan$i" >/dev/null 2>&1 || ip link add dev "vcan$i" type vcan
  ip link set "vcan$i" mtu 72 up
done
ip link show vcanc0 >/dev/null 2>&1 || ip link add dev vcanc0 type vcan
ip link set vcanc0 mtu 16 up
