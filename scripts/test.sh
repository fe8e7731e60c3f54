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
