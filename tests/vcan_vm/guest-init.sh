#!/bin/busybox sh
# /init of the vcan-vm guest (see vcan-vm.sh). Loads the CAN, V4L2
# (vivid) and 9p modules, builds an overlay of the host's read-only / with the working
# directory mounted read-write at its own path, creates the vcan
# interfaces, and runs /run/vmctl/cmd.sh in a chroot of it.
/bin/busybox mkdir -p /proc /sys /dev /bin /sbin /usr/bin /usr/sbin
/bin/busybox --install -s
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev
for m in $(cat /modules/order); do
  args=""
  [ -f "/modules/$m.args" ] && args=$(cat "/modules/$m.args")
  # shellcheck disable=SC2086 # the arguments are words
  insmod "/modules/$m.ko" $args || echo "vcan-vm guest: insmod $m failed"
done
mkdir -p /vmctl /host /ovl /newroot
mount -t 9p -o trans=virtio,version=9p2000.L vmctl /vmctl
mount -t 9p -o trans=virtio,version=9p2000.L,ro,cache=loose hostroot /host
mount -t tmpfs tmpfs /ovl
mkdir -p /ovl/upper /ovl/work
mount -t overlay overlay -o lowerdir=/host,upperdir=/ovl/upper,workdir=/ovl/work /newroot
for d in proc sys dev dev/pts dev/shm run tmp; do mkdir -p "/newroot/$d"; done
mount -t proc proc /newroot/proc
mount -t sysfs sysfs /newroot/sys
mount -t devtmpfs devtmpfs /newroot/dev
mount -t devpts devpts /newroot/dev/pts
mount -t tmpfs tmpfs /newroot/dev/shm
mount -t tmpfs tmpfs /newroot/run
mount -t tmpfs tmpfs /newroot/tmp
mkdir -p /newroot/run/vmctl
mount --bind /vmctl /newroot/run/vmctl
work=$(cat /vmctl/pwd)
mkdir -p "/newroot$work"
mount -t 9p -o trans=virtio,version=9p2000.L,cache=none rwdir "/newroot$work"

ip link set lo up
n=$(cat /vmctl/nvcan)
i=0
while [ "$i" -lt "$n" ]; do
  ip link add dev "vcan$i" type vcan && ip link set "vcan$i" mtu 72 && ip link set "vcan$i" up
  i=$((i + 1))
done
# One classic-only interface (MTU 16) for the classic-CAN tests.
ip link add dev vcanc0 type vcan && ip link set vcanc0 mtu 16 && ip link set vcanc0 up

set -o pipefail
chroot /newroot /bin/bash /run/vmctl/cmd.sh 2>&1 | cat > /dev/hvc0
echo $? > /vmctl/rc
sync
poweroff -f
