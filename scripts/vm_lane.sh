#!/usr/bin/env bash
# SocketCAN test lane: boots a VM (virtme-ng, TCG) with Debian's kernel, creates
# vcan0 inside it and runs the bus tests over real SocketCAN. For hosts whose
# kernel has no CAN (this CI machine, WSL2, containers). On a host that has
# vcan0 already, `CABLELOOP_REQUIRE_SOCKETCAN=1 pytest tests/firmware_iface` does the same directly.
#
# usage: scripts/vm_lane.sh [pytest args...]   (default: the bus tests' SocketCAN cases; the
#        virtual-bus cases of the same files run in the host suite)
#
# Compiled kernels: a cold numba compile under TCG takes ~10 min, so the kernels are compiled
# on the host for numba's "generic" x86-64 target (what the emulated CPU runs; numba keys its
# cache on the CPU name and features, both pinned here). That is cableloop's default target, so
# the host's own cache serves the VM (${NUMBA_CACHE_DIR:-${XDG_CACHE_HOME:-~/.cache}/cableloop/numba},
# keyed on the package source, cableloop/_numba_cache.py): after `make venv` or any run of this
# source there is nothing left to compile. CABLELOOP_VM_CACHE overrides the place.
#
# CABLELOOP_VM_GATE=FILE: prepare and boot now, beside other work (at the lowest priority), and
# run the tests, at this script's priority, once FILE says `go` (`stop`: end without them, exit
# 1). `CABLELOOP_VM_BESIDE=1 scripts/test.sh` uses it to boot the VM while the host suite runs
# and to start the timed tests in the VM only after the host's are over.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
VNG=$ROOT/.venv/bin/vng
export PATH="$ROOT/.venv/bin:$PATH"

need=()
ls /boot/vmlinuz-* >/dev/null 2>&1 || need+=(linux-image-amd64)
command -v qemu-system-x86_64 >/dev/null || need+=(qemu-system-x86)
command -v busybox >/dev/null || need+=(busybox-static)
command -v ip >/dev/null || need+=(iproute2)
command -v modprobe >/dev/null || need+=(kmod)
if [ ${#need[@]} -gt 0 ]; then
  echo "vm_lane: installing ${need[*]} (Debian packages)" >&2
  if [ "$(id -u)" -ne 0 ]; then echo "vm_lane: need root to apt-get install ${need[*]}" >&2; exit 2; fi
  apt-get update -q >/dev/null
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${need[@]}" >/dev/null
fi
[ -x "$VNG" ] || "$ROOT/.venv/bin/python" -m pip install -q 'virtme-ng>=1.30'

KERNEL=$(ls -1 /boot/vmlinuz-* | sort -V | tail -n 1)
OUT=$(mktemp -d /tmp/cableloop-vm.XXXXXX)
chmod 777 "$OUT"
ARGS=${*:-tests/firmware_iface/test_bus.py tests/integration/test_socketcan_hil.py -k socketcan}
VMC=${CABLELOOP_VM_CACHE:-${NUMBA_CACHE_DIR:-${XDG_CACHE_HOME:-$HOME/.cache}/cableloop/numba}}
mkdir -p "$VMC"
GATE=${CABLELOOP_VM_GATE:-}
LOW=()  # gated: the preparation and the boot only take what other work leaves idle
[ -z "$GATE" ] || LOW=(nice -n 19)
export NUMBA_CPU_NAME=generic NUMBA_CPU_FEATURES=""
echo "vm_lane: the kernels for the VM (generic x86-64) from $VMC, compiled on the host where missing" >&2
t0=$SECONDS
NUMBA_CACHE_DIR=$VMC "${LOW[@]}" "$ROOT/.venv/bin/cableloop" warm configs/planar.toml configs/spatial.toml --json \
  >"$OUT/host_warmup.json" 2>>"$OUT/host_warmup.log" || { echo "vm_lane: host warm-up failed:" >&2; cat "$OUT/host_warmup.log" >&2; exit 1; }
echo "vm_lane: kernels ready in $((SECONDS - t0)) s" >&2
# The example C port for the VM's node-process test, built here (a C compile under TCG is slow).
"${LOW[@]}" "$ROOT/.venv/bin/python" -c "import sys, pathlib; from cableloop.firmware_iface.cbuild import build_port; \
build_port(pathlib.Path(sys.argv[1]))" "$OUT/socketcan_node" 2>>"$OUT/host_warmup.log" \
  || echo "vm_lane: the C port did not build on the host; the VM builds it" >&2
echo "vm_lane: booting $KERNEL (TCG, this takes ~30-60 s)" >&2
# virtme-ng mounts fresh tmpfs over these in the guest: a checkout under one is shared explicitly.
SHARE=()
case "$ROOT/" in /var/tmp/*|/var/log/*|/var/cache/*|/run/*|/dev/shm/*) SHARE=(--rodir "$ROOT") ;; esac
set +e
if [ -n "$GATE" ]; then
  [ "$(cat "$GATE" 2>/dev/null || true)" != stop ] || { echo "vm_lane: stopped ($GATE) before the boot" >&2; exit 1; }
  : >"$OUT/gated"  # vm_inner.sh waits for $OUT/gate before its tests
fi
# In a session of its own, so that a stop ends qemu with it.
setsid "${LOW[@]}" timeout "$([ -n "$GATE" ] && echo 3600 || echo 1800)" "$VNG" --disable-kvm -r "$KERNEL" --memory 2G --cpus 2 \
  --rwdir "$OUT" --rwdir "$VMC" "${SHARE[@]}" \
  --exec "bash $ROOT/scripts/vm_inner.sh $OUT $VMC $ARGS" </dev/null >"$OUT/vng.log" 2>&1 &
vm=$!
stop_vm() { kill -TERM -- "-$vm" 2>/dev/null; wait "$vm" 2>/dev/null; }
trap stop_vm INT TERM
if [ -n "$GATE" ]; then
  verdict=
  while kill -0 "$vm" 2>/dev/null; do
    verdict=$(cat "$GATE" 2>/dev/null || true)
    [ -n "$verdict" ] && break
    sleep 0.5
  done
  if [ "$verdict" = go ]; then
    # Every thread of the VM back to this script's priority for the timed tests (raising a
    # priority needs root; without it they stay low, which only costs time when others compete).
    [ "$(id -u)" -ne 0 ] || ps -eLo tid=,pgid= | awk -v g="$vm" '$2 == g { print $1 }' \
      | xargs -r renice -n $(ps -o nice= -p $$) -p >/dev/null
    echo "vm_lane: the host's tests are over; the SocketCAN tests start" >&2
    echo go >"$OUT/gate"
  elif [ -n "$verdict" ]; then
    stop_vm
    echo "vm_lane: stopped ($GATE: $verdict) before the SocketCAN tests" >&2
    exit 1
  fi
fi
wait "$vm"
vrc=$?
trap - INT TERM
set -e
cat "$OUT/pytest.log" 2>/dev/null || { echo "vm_lane: no pytest log; VM output:" >&2; tail -50 "$OUT/vng.log" >&2; }
rc=$(cat "$OUT/rc" 2>/dev/null || echo 99)
echo "vm_lane: vng exit $vrc, pytest exit $rc, SocketCAN tests passed: $(grep -c 'socketcan\] PASSED' "$OUT/pytest.log" 2>/dev/null || echo 0)"
[ "$rc" -eq 0 ] || exit 1
grep -q 'socketcan\] PASSED' "$OUT/pytest.log" || { echo "vm_lane: no test ran over socketcan" >&2; exit 1; }
