#!/usr/bin/env bash
# mypy over the installed layout: the design's folders appear under one cableloop/ package
# through a tree of symbolic links (mypy does not read setuptools' package-dir mapping).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
T=$(mktemp -d /tmp/cableloop-mypy.XXXXXX)
trap 'rm -rf "$T"' EXIT
mkdir "$T/cableloop"
for f in cableloop/*; do ln -s "$ROOT/$f" "$T/cableloop/"; done
for d in mechanism firmware_iface controller hil_sim telemetry; do ln -s "$ROOT/$d" "$T/cableloop/$d"; done
cd "$T"
"$ROOT/.venv/bin/mypy" --config-file "$ROOT/pyproject.toml" --cache-dir "$ROOT/.mypy_cache" -p cableloop "$@"
