"""``CABLELOOP_TEST_GATE=FILE``: a pytest session that imports and collects at once and runs
its first test only when FILE says ``go`` (scripts/vm_inner.sh: the VM booted beside the host
suite runs its timed tests after the host's)."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import pytest


def pytest_collection_finish(session: pytest.Session) -> None:
    """Collected (the imports done): wait until the gate file says ``go``; anything else in it
    ends the session before its first test."""
    gate = os.environ.get("CABLELOOP_TEST_GATE")
    if not gate or session.config.option.collectonly:
        return
    t0 = time.monotonic()
    verdict = ""
    while not verdict:
        try:
            verdict = Path(gate).read_text().strip()
        except FileNotFoundError:
            pass
        if not verdict:
            time.sleep(0.5)
    print(f"\ncableloop: waited {time.monotonic() - t0:.0f} s for {gate}: {verdict}", file=sys.stderr)
    if verdict != "go":
        pytest.exit(f"{gate} says {verdict!r}, not 'go'", returncode=pytest.ExitCode.INTERRUPTED)
