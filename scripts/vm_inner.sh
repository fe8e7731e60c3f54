#!/usr/bin/env bash
# Runs inside the VM (see vm_lane.sh): vcan0, then pytest over SocketCAN.
OUT=$1; shift
cd "$(dirname "$0")/.."
{
  modprobe vcan && ip link add dev vcan0 type vcan && ip link set vcan0 mtu 72 && ip link set up vcan0  # mtu 72: CAN FD
  ip -details link show vcan0
  uname -r
} >"$OUT/setup.log" 2>&1
export CABLELOOP_REQUIRE_SOCKETCAN=1 CABLELOOP_SOCKETCAN=vcan0 PYTHONDONTWRITEBYTECODE=1
export HYPOTHESIS_STORAGE_DIRECTORY="$OUT/hypothesis"
export NUMBA_CACHE_DIR="$OUT/numba"  # the host tree is read-only in the VM
cat "$OUT/setup.log" >"$OUT/pytest.log"
# The kernels compiled once before any timed test: the cache starts empty here (and a host's
# cache would not fit the emulated CPU), and a cold compile under TCG takes minutes.
.venv/bin/cableloop hil configs/planar.toml --periods 1 --ramp-periods 1 --json >"$OUT/warmup.json" 2>>"$OUT/pytest.log"
.venv/bin/python -m pytest -v -p no:cacheprovider --basetemp="$OUT/tmp" "$@" >>"$OUT/pytest.log" 2>&1
echo $? >"$OUT/rc"
