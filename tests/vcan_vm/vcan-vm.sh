#!/usr/bin/env bash
# vcan-vm.sh — run a command inside a throw-away QEMU guest that has a real
# Linux CAN stack (vcan0..vcanN-1 with CAN-FD MTU, vcanc0 classic-only) and
# a real V4L2 stack (the `vivid` test driver: one video capture node).
#
#   tests/vcan_vm/vcan-vm.sh [--] COMMAND [ARGS...]
#
# For machines whose kernel has no CAN (CONFIG_CAN unset), such as the CI
# machines of this project. It boots the stock Debian generic kernel (which
# ships CAN, vcan, vivid and 9p as modules) under QEMU with software emulation
# (TCG), shares the host's / read-only and the current directory read-write
# at the same paths, runs COMMAND as root in a chroot of that view, and
# exits with COMMAND's exit status. Build on the host; run binaries in the
# guest (the guest is ~10x slower). Design notes: tests/README.md.
#
# Needs: qemu-system-x86 (qemu-system-x86_64), xz-utils, cpio, apt-get (to
# download, not install, the kernel and busybox-static .debs the first time).
#
# Environment:
#   VCANVM_CACHE       cache of kernel/initrd (default /tmp/openarm-vcanvm-cache)
#   VCANVM_TIMEOUT     seconds before the guest is killed (default 900; exit 124)
#   VCANVM_SMP         guest CPUs (default: host CPUs)
#   VCANVM_MEM_MB      guest memory (default 1024)
#   VCANVM_INTERFACES  number of FD vcan interfaces (default 16)
#   VCANVM_KPKG        kernel package to use (default: what linux-image-amd64 depends on)
#   VCANVM_ACCEL       tcg (default) or kvm (only on hosts with real VT-x/AMD-V)
set -euo pipefail

usage() { sed -n '2,27p' "$0" | sed 's/^# \{0,1\}//'; }
if [[ $# -eq 0 || "$1" == "-h" || "$1" == "--help" ]]; then usage; exit 2; fi
[[ "$1" == "--" ]] && shift

CACHE=${VCANVM_CACHE:-/tmp/openarm-vcanvm-cache}
TIMEOUT=${VCANVM_TIMEOUT:-900}
SMP=${VCANVM_SMP:-$(nproc)}
MEM=${VCANVM_MEM_MB:-1024}
NVCAN=${VCANVM_INTERFACES:-16}
ACCEL=${VCANVM_ACCEL:-tcg}

die() { echo "vcan-vm: $*" >&2; exit 125; }
for tool in qemu-system-x86_64 xz cpio dpkg-deb apt-get; do
  command -v "$tool" >/dev/null || die "missing '$tool': apt-get install -y qemu-system-x86 xz-utils cpio"
done

# ---------------------------------------------------------------------------
# Cache: kernel (PVH vmlinux), modules, busybox initramfs. Built once.
build_cache() {
  local work kpkg kdeb bdeb
  work=$(mktemp -d "${CACHE}.build.XXXXXX")
  chmod 755 "$work"   # apt-get download runs as _apt
  trap 'rm -rf "$work"' RETURN
  kpkg=${VCANVM_KPKG:-$(apt-cache depends linux-image-amd64 2>/dev/null | awk '/Depends: linux-image-[0-9]/ {print $2; exit}')}
  [[ -n "$kpkg" ]] || die "cannot resolve the kernel package (run 'apt-get update', or set VCANVM_KPKG=linux-image-6.1.0-NN-amd64)"
  echo "vcan-vm: building cache in $CACHE from $kpkg (first run only)" >&2
  (cd "$work" && apt-get download -qq -o APT::Sandbox::User=root "$kpkg" busybox-static >/dev/null) \
    || die "apt-get download $kpkg busybox-static failed (run 'apt-get update' first)"
  kdeb=$(ls "$work"/linux-image-*.deb)
  bdeb=$(ls "$work"/busybox-static_*.deb)

  mkdir -p "$work/k" "$work/b"
  dpkg-deb --fsys-tarfile "$kdeb" | tar -x -C "$work/k" --wildcards \
    './boot/vmlinuz-*' \
    '*/kernel/net/can/*' '*/kernel/drivers/net/can/*' '*/kernel/net/9p/*' '*/kernel/fs/9p/*' \
    '*/kernel/fs/netfs/*' '*/kernel/fs/fscache/*' '*/kernel/fs/overlayfs/*' '*/kernel/drivers/virtio/*' \
    '*/kernel/drivers/char/*' '*/kernel/drivers/media/*' 2>/dev/null || true
  dpkg-deb -x "$bdeb" "$work/b"

  # vmlinux: the xz payload of the bzImage. QEMU boots it directly (PVH)
  # on microvm, which saves the in-guest decompression (~5 s under TCG).
  local vmlinuz off
  vmlinuz=$(ls "$work"/k/boot/vmlinuz-*)
  off=$(LC_ALL=C grep -obUaP '\xFD7zXZ\x00' "$vmlinuz" | head -n 1 | cut -d: -f1 || true)
  if [[ -n "$off" ]]; then
    tail -c +$((off + 1)) "$vmlinuz" | xz -dc --single-stream > "$work/vmlinux" 2>/dev/null || true
  fi
  if [[ "$(head -c 4 "$work/vmlinux" 2>/dev/null | od -An -tx1 | tr -d ' ')" != "7f454c46" ]]; then
    rm -f "$work/vmlinux"
    echo "vcan-vm: no PVH vmlinux; falling back to the slower -M pc boot" >&2
  fi

  # Modules: resolve dependencies from each .ko's modinfo (the .deb has no modules.dep).
  local root="$work/rootfs"
  mkdir -p "$root/bin" "$root/modules"
  cp "$work/b/bin/busybox" "$root/bin/busybox"
  declare -A path_of=()
  while IFS= read -r -d '' ko; do
    local name
    name=$(basename "$ko"); name=${name%.xz}; name=${name%.ko}; name=${name//-/_}
    if [[ "$ko" == *.xz ]]; then xz -dc "$ko" > "${ko%.xz}"; ko=${ko%.xz}; fi
    path_of[$name]=$ko
  done < <(find "$work/k" -name '*.ko' -print0 -o -name '*.ko.xz' -print0)
  local order=() seen=" "
  visit() {
    local m=$1 deps d
    [[ "$seen" == *" $m "* ]] && return 0
    seen+="$m "
    [[ -n "${path_of[$m]:-}" ]] || return 0   # built into the kernel
    deps=$(LC_ALL=C grep -aoP 'depends=[a-z0-9_,-]*' "${path_of[$m]}" | head -n 1 | cut -d= -f2 | tr ',' ' ')
    for d in $deps; do visit "${d//-/_}"; done
    order+=("$m")
  }
  for m in virtio_mmio virtio_pci virtio_console virtio_rng 9pnet_virtio 9p overlay can_raw can_bcm can_gw vcan vxcan \
    vivid; do
    visit "$m"
  done
  for m in "${order[@]}"; do cp "${path_of[$m]}" "$root/modules/$m.ko"; done
  printf '%s\n' "${order[@]}" > "$root/modules/order"
  # vivid: one instance with only its video capture node (no output, VBI,
  # radio, SDR or touch nodes the tests do not use).
  echo "n_devs=1 node_types=0x1" > "$root/modules/vivid.args"
  cp "$(dirname "$0")/guest-init.sh" "$root/init"
  chmod +x "$root/init"
  (cd "$root" && find . | cpio -o -H newc --quiet) > "$work/initrd"

  mkdir -p "$CACHE"
  cp "$vmlinuz" "$CACHE/vmlinuz"
  [[ -f "$work/vmlinux" ]] && cp "$work/vmlinux" "$CACHE/vmlinux"
  cp "$work/initrd" "$CACHE/initrd"
  cache_key > "$CACHE/init.sha256"
}

# The cache is rebuilt when the guest's init or this script (its module
# list) changes.
cache_key() {
  cat "$(dirname "$0")/guest-init.sh" "$0" | sha256sum | cut -d' ' -f1
}

mkdir -p "$(dirname "$CACHE")"
exec 9>"$CACHE.lock"
flock 9
init_sum=$(cache_key)
if [[ ! -f "$CACHE/initrd" || "$(cat "$CACHE/init.sha256" 2>/dev/null)" != "$init_sum" ]]; then
  rm -rf "$CACHE"
  build_cache
fi
flock -u 9

# ---------------------------------------------------------------------------
# One run.
rundir=$(mktemp -d /tmp/vcan-vm-run.XXXXXX)
qemu_pid=
cleanup() {
  [[ -n "$qemu_pid" ]] && kill "$qemu_pid" 2>/dev/null && wait "$qemu_pid" 2>/dev/null
  rm -rf "$rundir"
}
trap cleanup EXIT
trap 'cleanup; exit 130' INT
trap 'cleanup; exit 143' TERM
trap 'cleanup; exit 129' HUP

{
  export -p | grep -vE '^declare -x (PWD|OLDPWD|SHLVL|_)=' | grep -v '^declare -[a-zA-Z]*r' || true
  printf 'cd %q\n' "$PWD"
  printf '%q ' "$@"; echo
} > "$rundir/cmd.sh"
echo "$PWD" > "$rundir/pwd"
echo "$NVCAN" > "$rundir/nvcan"

khz=$(awk -F: '/^cpu MHz/ {printf "%d", $2 * 1000; exit}' /proc/cpuinfo)
append="console=ttyS0 quiet loglevel=4 panic=-1 mitigations=off tsc_early_khz=${khz:-2000000}"
accel=(-accel "tcg,thread=multi" -cpu max)
[[ "$ACCEL" == "kvm" ]] && accel=(-accel kvm -cpu host)
common=(-m "$MEM" -smp "$SMP" -nodefaults -display none -no-reboot -serial "file:$rundir/console.log")
shares=(
  -fsdev "local,id=vmctl,path=$rundir,security_model=none,multidevs=remap"
  -fsdev "local,id=hostroot,path=/,security_model=none,multidevs=remap,readonly=on"
  -fsdev "local,id=rwdir,path=$PWD,security_model=none,multidevs=remap"
)
if [[ -f "$CACHE/vmlinux" ]]; then
  machine=(-M microvm,x-option-roms=off,rtc=on -kernel "$CACHE/vmlinux" -initrd "$CACHE/initrd" -append "$append pci=off"
    -device virtio-rng-device -device virtio-serial-device -chardev stdio,id=out,signal=off -device virtconsole,chardev=out
    -device virtio-9p-device,fsdev=vmctl,mount_tag=vmctl -device virtio-9p-device,fsdev=hostroot,mount_tag=hostroot
    -device virtio-9p-device,fsdev=rwdir,mount_tag=rwdir)
else
  machine=(-M pc -kernel "$CACHE/vmlinuz" -initrd "$CACHE/initrd" -append "$append"
    -device virtio-rng-pci -device virtio-serial-pci -chardev stdio,id=out,signal=off -device virtconsole,chardev=out
    -device virtio-9p-pci,fsdev=vmctl,mount_tag=vmctl -device virtio-9p-pci,fsdev=hostroot,mount_tag=hostroot
    -device virtio-9p-pci,fsdev=rwdir,mount_tag=rwdir)
fi

qemu-system-x86_64 "${accel[@]}" "${common[@]}" "${shares[@]}" "${machine[@]}" </dev/null &
qemu_pid=$!
deadline=$((SECONDS + TIMEOUT))
while kill -0 "$qemu_pid" 2>/dev/null; do
  if (( SECONDS >= deadline )); then
    echo "vcan-vm: timed out after ${TIMEOUT}s" >&2
    exit 124
  fi
  sleep 0.2
done
wait "$qemu_pid" || true
qemu_pid=
if [[ ! -f "$rundir/rc" ]]; then
  echo "vcan-vm: the guest did not report an exit status; console log:" >&2
  tail -n 40 "$rundir/console.log" >&2 || true
  exit 125
fi
exit "$(cat "$rundir/rc")"
