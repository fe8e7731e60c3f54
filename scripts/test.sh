#!/usr/bin/env bash
# The whole test suite: pytest on the host; exits non-zero on any failure,
# including pytest's exit 5 ("no tests collected").
set -uo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
"$BIN/python" -m pytest -q -p no:cacheprovider "$@"
rc=$?
if [ "$rc" -ne 0 ]; then
  [ "$rc" -eq 5 ] && echo "test.sh: pytest collected no tests: failing" >&2
  exit "$rc"
fi
# SocketCAN lane: the bus tests again over real SocketCAN vcan, in a VM when the
# host kernel has no CAN, directly when vcan0 exists.
if ip link show vcan0 >/dev/null 2>&1; then
  CABLELOOP_REQUIRE_SOCKETCAN=1 "$BIN/python" -m pytest -q -p no:cacheprovider tests/firmware_iface/test_bus.py || exit 1
else
  bash scripts/vm_lane.sh || exit 1
fi
