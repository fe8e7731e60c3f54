#!/usr/bin/env bash
# Runs inside the VM (see vm_lane.sh): vcan0, then pytest over SocketCAN.
OUT=$1; VMC=$2; shift 2
cd "$(dirname "$0")/.."
{
  modprobe vcan && ip link add dev vcan0 type vcan && ip link set vcan0 mtu 72 && ip link set up vcan0  # mtu 72: CAN FD
  ip -details link show vcan0
  uname -r
} >"$OUT/setup.log" 2>&1
export CABLELOOP_REQUIRE_SOCKETCAN=1 CABLELOOP_SOCKETCAN=vcan0 PYTHONDONTWRITEBYTECODE=1
export HYPOTHESIS_STORAGE_DIRECTORY="$OUT/hypothesis"
[ -x "$OUT/socketcan_node" ] && export CABLELOOP_NODE_PORT="$OUT/socketcan_node"  # built by vm_lane.sh on the host
# The kernels compiled by vm_lane.sh on the host for the generic target (the host tree is
# read-only in the VM; the cache directory is shared read-write), and built ahead of time for it:
# every process, `cableloop run` too, loads that module instead of importing numba (under
# emulation the imports are most of a process start).
export NUMBA_CACHE_DIR="$VMC" NUMBA_CPU_NAME=generic NUMBA_CPU_FEATURES="" CABLELOOP_AOT=1
cat "$OUT/setup.log" >"$OUT/pytest.log"
# Booted beside the host suite: pytest imports and collects now and waits for $OUT/gate before
# its first test (tests/_gate.py), so the timed tests run after the host's.
[ -e "$OUT/gated" ] && export CABLELOOP_TEST_GATE="$OUT/gate"
# Without the host's ahead-of-time module, one HIL run compiles (or loads) every kernel before
# the timed tests (a cold compile under TCG takes minutes); with it there is nothing to compile.
if AOT=$(.venv/bin/python -c "import sys; from cableloop import _jit; p = _jit.aot_path(); sys.exit(not (p and p.is_file()) or print(p))"); then
  echo "vm_inner: kernels from the ahead-of-time module $AOT" >>"$OUT/pytest.log"
else
  t0=$SECONDS
  .venv/bin/cableloop hil configs/planar.toml --periods 1 --ramp-periods 1 --json >"$OUT/warmup.json" 2>>"$OUT/pytest.log"
  echo "vm_inner: warm-up run in $((SECONDS - t0)) s" >>"$OUT/pytest.log"
fi
.venv/bin/python -m pytest -v --durations=12 -p no:cacheprovider --basetemp="$OUT/tmp" "$@" >>"$OUT/pytest.log" 2>&1
echo $? >"$OUT/rc"
