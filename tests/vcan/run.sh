#!/usr/bin/env bash
# The virtual-CAN harness: runs the CAN tests against real kernel SocketCAN.
#
#   tests/vcan/run.sh
#
# On a kernel with vcan it creates vcan0 and runs them natively. On a kernel without AF_CAN
# (these CI machines) it boots Debian's kernel under QEMU (TCG) with an initramfs holding the
# test binaries, busybox, can-utils and tc, loads can, can-raw, can-dev and vcan, brings vcan0
# up, runs the tests there and reports their output and exit status back. It installs what
# it needs (qemu-system-x86, busybox-static, can-utils, cpio, the kernel package) itself and
# says which mode it used.
set -euo pipefail
cd "$(dirname "$0")/../.."
root=$(pwd)
work=target/vcan
mkdir -p "$work"

# The binaries, from the same build as `cargo test --workspace` (so nothing is rebuilt): the
# kernel-CAN test binaries, the gateway and the plant.
mapfile -t artifacts < <(cargo test -q --workspace --no-run --message-format=json 2>/dev/null |
  python3 -c 'import json,sys
for l in sys.stdin:
    m = json.loads(l)
    if m.get("reason") != "compiler-artifact" or not m.get("executable"):
        continue
    name, kind = m["target"]["name"], m["target"]["kind"]
    if kind == ["test"] and name in ("vcan", "vcan_closed_loop", "vcan_drive_faults", "vcan_cia402"):
        print("test", m["executable"])
    elif kind == ["bin"] and name in ("ugv-gateway", "ugv-plant") and not m["profile"]["test"]:
        print(name, m["executable"])')
bins=()
for a in "${artifacts[@]}"; do
  case "$a" in
    "test "*) bins+=("${a#test }") ;;
    "ugv-gateway "*) gateway_bin="${a#ugv-gateway }" ;;
    "ugv-plant "*) plant_bin="${a#ugv-plant }" ;;
  esac
done
[ -n "${gateway_bin:-}" ] && [ -n "${plant_bin:-}" ] || { echo "vcan: the gateway or plant binary was not built" >&2; exit 1; }
export UGV_PLANT="$plant_bin"
[ ${#bins[@]} -gt 0 ] || { echo "vcan: no test binaries were built" >&2; exit 1; }

# The CiA 402 test prints its capture of the bring-up and the first cycles (UGV-CAPTURE) and
# what our codec read from each frame (UGV-EXPECT); the Python canopen package (PyPI) decodes
# the capture with our EDS here, on the host (the VM has no Python), and must read the same.
canopen_check() {
  tr -d '\r' < "$1" | sed -n 's/^UGV-CAPTURE //p' > "$work/cia402-capture.log"
  tr -d '\r' < "$1" | sed -n 's/^UGV-EXPECT //p' > "$work/cia402-expect.jsonl"
  [ -s "$work/cia402-capture.log" ] || { echo "vcan: FAILED at canopen: no CiA 402 capture in the test output" >&2; return 1; }
  local py=${UGV_PYTHON:-target/pyenv/bin/python} out
  if out=$("$py" tests/can/canopen_decode.py drivers/cia402/ugv-cia402.eds 3,4 \
      --expect "$work/cia402-expect.jsonl" < "$work/cia402-capture.log"); then
    echo "vcan: canopen decodes the CiA 402 capture as we do: $out"
  else
    echo "vcan: FAILED at canopen: it decodes the CiA 402 capture otherwise: $out"
    return 1
  fi
}

native() {
  ip link add dev vcan0 type vcan 2>/dev/null || ip link show vcan0 >/dev/null 2>&1 || return 1
  ip link set up vcan0
  echo "== vcan: native mode (host kernel $(uname -r))"
  local rc=0
  : > "$work/native.log"
  for b in "${bins[@]}"; do
    UGV_VCAN=vcan0 "$b" --ignored --test-threads=1 --nocapture 2>&1 | tee -a "$work/native.log"
    [ "${PIPESTATUS[0]}" = 0 ] || rc=1
  done
  canopen_check "$work/native.log" || rc=1
  return $rc
}

if [ "$(id -u)" = 0 ] && modprobe vcan 2>/dev/null; then
  native
  exit $?
fi

echo "== vcan: VM mode (host kernel $(uname -r) has no vcan): Debian kernel under QEMU/TCG"
need=()
command -v qemu-system-x86_64 >/dev/null || need+=(qemu-system-x86)
[ -x /bin/busybox ] && /bin/busybox --list | grep -x insmod >/dev/null || need+=(busybox-static)
command -v candump >/dev/null || need+=(can-utils)
command -v cpio >/dev/null || need+=(cpio)
command -v strip >/dev/null || need+=(binutils)
command -v tc >/dev/null || need+=(iproute2)   # a dropping qdisc makes sends fail with ENOBUFS
if [ ${#need[@]} -gt 0 ]; then
  echo "== vcan: installing ${need[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get install -y -q --no-install-recommends "${need[@]}" >/dev/null 2>&1 ||
    { apt-get update -q >/dev/null && apt-get install -y -q --no-install-recommends "${need[@]}" >/dev/null; }
fi

# The kernel: the newest Debian 6.1 amd64 image, downloaded once into target/vcan.
if ! ls "$work"/kernel/boot/vmlinuz-* >/dev/null 2>&1; then
  pkg=$(apt-cache depends linux-image-amd64 2>/dev/null | awk '/Depends: linux-image-/{print $2; exit}')
  [ -n "$pkg" ] || { apt-get update -q >/dev/null; pkg=$(apt-cache depends linux-image-amd64 | awk '/Depends: linux-image-/{print $2; exit}'); }
  echo "== vcan: downloading $pkg"
  (cd "$work" && rm -f linux-image-*.deb && apt-get download "$pkg" >/dev/null 2>&1)
  rm -rf "$work/kernel" && dpkg-deb -x "$work"/linux-image-*.deb "$work/kernel"
fi
vmlinuz=$(ls "$work"/kernel/boot/vmlinuz-* | head -1)
kver=${vmlinuz##*/vmlinuz-}
mods="$work/kernel/lib/modules/$kver/kernel"

# The initramfs: busybox, can-utils with their libraries, the test binaries, the modules.
rd="$work/initramfs"
rm -rf "$rd" && mkdir -p "$rd"/{bin,sbin,lib,lib64,proc,sys,dev,tmp,tests,modules}
cp /bin/busybox "$rd/bin/"
for app in sh mount insmod ip sleep cat echo poweroff mkdir ls; do ln -s busybox "$rd/bin/$app"; done
copy_with_libs() {
  cp "$1" "$2"
  ldd "$1" 2>/dev/null | awk '/=> \//{print $3} /^\t\/lib/{print $1}' | while read -r lib; do
    mkdir -p "$rd$(dirname "$lib")" && cp -n "$lib" "$rd$lib"
  done
}
for tool in candump cansend cangen tc; do copy_with_libs "$(command -v $tool)" "$rd/bin/"; done
i=0
for b in "${bins[@]}"; do copy_with_libs "$b" "$rd/tests/t$i"; i=$((i + 1)); done
# The gateway test starts the gateway by its build path and reads configs/ from the workspace.
for b in "$gateway_bin" "$plant_bin"; do mkdir -p "$rd$(dirname "$b")"; copy_with_libs "$b" "$rd$b"; done
# Debug info is most of a debug build: without it the initramfs unpacks in the VM's memory.
strip --strip-debug "$rd"/tests/t* "$rd$gateway_bin" "$rd$plant_bin"
mkdir -p "$rd$root/configs" && cp "$root"/configs/*.toml "$rd$root/configs/"
gw_test_dir=$(dirname "$(cargo metadata --format-version 1 --no-deps | python3 -c 'import json,sys
for p in json.load(sys.stdin)["packages"]:
    if p["name"] == "ugv-gateway": print(p["manifest_path"])')")
mkdir -p "$rd$gw_test_dir"
for m in net/can/can.ko net/can/can-raw.ko drivers/net/can/dev/can-dev.ko drivers/net/can/vcan.ko; do
  cp "$mods/$m" "$rd/modules/"
done
cat > "$rd/init" <<'INIT'
#!/bin/sh
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev
# /tmp stays on the initramfs: the build may live under it (CARGO_TARGET_DIR=/tmp/...).
for m in can can-raw can-dev vcan; do insmod /modules/$m.ko || echo "UGV-VCAN insmod $m failed"; done
ip link set lo up
ip link add dev vcan0 type vcan && ip link set up vcan0
export PATH=/bin UGV_VCAN=vcan0 HOME=/tmp UGV_PLANT=@PLANT@
rc=0
for t in /tests/*; do "$t" --ignored --test-threads=1 --nocapture || rc=$?; done
echo "UGV-VCAN-EXIT $rc"
poweroff -f
INIT
sed -i "s|@PLANT@|$plant_bin|" "$rd/init"
chmod +x "$rd/init"
(cd "$rd" && find . | cpio -o -H newc 2>/dev/null | gzip -1) > "$work/initramfs.cpio.gz"

log="$work/console.log"
timeout 600 qemu-system-x86_64 -accel tcg,thread=multi -smp 2 -m 2048 -nographic -no-reboot \
  -kernel "$vmlinuz" -initrd "$work/initramfs.cpio.gz" \
  -append "console=ttyS0 quiet panic=-1 rdinit=/init" > "$log" 2>&1 || true
# The tests' own lines, and each failure's message (the two lines after "panicked at").
tr -d '\r' < "$log" | awk '/panicked at/ { print; for (i = 0; i < 2 && (getline l) > 0; i++) print l; next }
  /^running|^test |UGV-VCAN|assert|^flood:|^vcan:|timed out/'
rc=$(tr -d '\r' < "$log" | sed -n 's/^UGV-VCAN-EXIT \([0-9]*\)$/\1/p' | tail -1)
[ -n "$rc" ] || { echo "vcan: the VM did not report an exit status; console log: $log" >&2; tail -20 "$log" >&2; exit 1; }
canopen_check "$log" || rc=1
# Repeated last, where a truncated CI log still shows them.
[ "$rc" = 0 ] || tr -d '\r' < "$log" | awk '/panicked at/ { getline l; print "vcan: FAILED at " $NF " " l }'
exit "$rc"
