#!/usr/bin/env bash
# The whole test suite: pytest on the host; exits non-zero on any failure,
# including pytest's exit 5 ("no tests collected").
set -uo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
# The dashboard test drives Debian's chromium through chromium-driver (never a downloaded browser).
if ! command -v chromium >/dev/null || ! command -v chromedriver >/dev/null; then
  if [ "$(id -u)" -eq 0 ]; then
    echo "test.sh: installing chromium chromium-driver (Debian packages)" >&2
    apt-get update -q >/dev/null && DEBIAN_FRONTEND=noninteractive \
      apt-get install -y -q --no-install-recommends chromium chromium-driver >/dev/null
  else
    echo "test.sh: chromium + chromium-driver missing and not root: the dashboard test will fail" >&2
  fi
fi
# SocketCAN lane: the bus tests again over real SocketCAN vcan, directly when vcan0 exists,
# else in a VM, after the host suite. CABLELOOP_VM_BESIDE=1 (for machines with cores to spare:
# on 2 cores it gains nothing, docs/benchmarks/startup_and_suite.md): the VM's preparation
# (the example C port, any kernel the host's cache lacks) and boot run beside the host suite at
# the lowest priority, and its timed tests start after the host's, at this script's priority
# (CABLELOOP_VM_GATE).
LANE=
if ! ip link show vcan0 >/dev/null 2>&1 && [ "${CABLELOOP_VM_BESIDE:-0}" = 1 ]; then
  VMDIR=$(mktemp -d /tmp/cableloop-lane.XXXXXX)
  CABLELOOP_VM_GATE=$VMDIR/gate bash scripts/vm_lane.sh >"$VMDIR/lane.log" 2>&1 &
  LANE=$!
  echo "test.sh: the VM lane prepares and boots beside the host suite (its log: $VMDIR/lane.log)" >&2
  lane_end() {  # on any exit: a lane still waiting is stopped (and its VM with it)
    kill -0 "$LANE" 2>/dev/null && echo stop >"$VMDIR/gate"
    wait "$LANE" 2>/dev/null
    rm -rf "$VMDIR"
  }
  trap lane_end EXIT
fi
host() {
  # Static checks first: ruff (rule set in pyproject.toml) and mypy (strict on the model, the
  # protocol and the controller).
  if [ $# -eq 0 ]; then
    "$BIN/ruff" check . || return 1
    bash scripts/typecheck.sh || return 1
  fi
  "$BIN/python" -m pytest -q -p no:cacheprovider -n "${CABLELOOP_TEST_WORKERS:-auto}" --dist loadgroup \
    --durations=12 "$@"
  local rc=$?
  [ "$rc" -eq 5 ] && echo "test.sh: pytest collected no tests: failing" >&2
  return "$rc"
}
host "$@"
rc=$?
[ "$rc" -eq 0 ] || exit "$rc"
if ip link show vcan0 >/dev/null 2>&1; then
  CABLELOOP_REQUIRE_SOCKETCAN=1 "$BIN/python" -m pytest -q -p no:cacheprovider tests/firmware_iface/test_bus.py \
    tests/integration/test_socketcan_hil.py || exit 1
elif [ -n "$LANE" ]; then
  echo go >"$VMDIR/gate"
  tail -n +1 -f --pid="$LANE" "$VMDIR/lane.log"
  wait "$LANE" || exit 1
else
  bash scripts/vm_lane.sh || exit 1
fi
