"""scripts/bench_loop.py: the host's steal time read from a /proc/stat-format file."""

from __future__ import annotations

import math
import os
import sys

from tests.conftest import ROOT

sys.path.insert(0, str(ROOT / "scripts"))
from bench_loop import steal_s  # noqa: E402


def test_steal_is_the_eighth_field_per_cpu(tmp_path):
    hz = os.sysconf("SC_CLK_TCK")
    stat = tmp_path / "stat"
    stat.write_text("cpu  10 0 5 100 0 0 0 999 0 0\n"  # the all-CPU line: never counted twice
                    "cpu0 5 0 2 50 0 0 0 3 0 0\n"
                    "cpu1 5 0 3 50 0 0 0 7 0 0\n"
                    "intr 12345\n")
    assert math.isclose(steal_s({1}, stat), 7 / hz)
    assert math.isclose(steal_s(None, stat), 10 / hz)
    assert math.isnan(steal_s({5}, stat))  # no such CPU: not zero
    assert math.isnan(steal_s(None, tmp_path / "missing"))

