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
# Static checks first: ruff (rule set in pyproject.toml) and mypy (strict on the model, the
# protocol and the controller).
if [ $# -eq 0 ]; then
  "$BIN/ruff" check . || exit 1
  bash scripts/typecheck.sh || exit 1
fi
"$BIN/python" -m pytest -q -p no:cacheprovider -n "${CABLELOOP_TEST_WORKERS:-auto}" --dist loadgroup --durations=12 "$@"
rc=$?
if [ "$rc" -ne 0 ]; then
  [ "$rc" -eq 5 ] && echo "test.sh: pytest collected no tests: failing" >&2
  exit "$rc"
fi
# SocketCAN lane: the bus tests again over real SocketCAN vcan, in a VM when the
# host kernel has no CAN, directly when vcan0 exists.
if ip link show vcan0 >/dev/null 2>&1; then
  CABLELOOP_REQUIRE_SOCKETCAN=1 "$BIN/python" -m pytest -q -p no:cacheprovider tests/firmware_iface/test_bus.py \
    tests/integration/test_socketcan_hil.py || exit 1
else
  bash scripts/vm_lane.sh || exit 1
fi
