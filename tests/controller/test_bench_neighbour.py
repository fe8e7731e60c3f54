"""scripts/bench_loop.py's neighbour load (scripts/c/neighbour_load.c) and its CPU-time reader:
what the C baselines' 'neighbour loaded' floor rests on."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import pytest

from tests.conftest import ROOT

sys.path.insert(0, str(ROOT / "scripts"))
from bench_loop import _cpu_s, _exe  # noqa: E402

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="needs a C compiler")


@pytest.fixture(scope="module")
def load_exe(tmp_path_factory):
    return _exe("neighbour_load", tmp_path_factory.mktemp("c"))


@pytest.mark.parametrize("args", [["1000", "1"], ["1000", "1", "1.0"], ["1000", "1", "-0.1"], ["0", "1", "0.2"],
                                  ["1000", "0", "0.2"], ["1000", "1", "0.2", "2"]])
def test_bad_arguments_are_refused(load_exe, args):
    p = subprocess.run([str(load_exe), *args], capture_output=True, text=True, timeout=10)
    assert p.returncode == 2 and ("expected" in p.stderr or "usage" in p.stderr)


def test_the_load_uses_the_cpu_it_is_asked_for_and_a_zero_load_does_not(load_exe):
    # CPU time, not latency: a busy loop accrues it whatever the host's noise (bounds are loose)
    busy = json.loads(subprocess.run([str(load_exe), "1000", "0.5", "0.5", "0.5"], capture_output=True, text=True,
                                     check=True, timeout=20).stdout)
    idle = json.loads(subprocess.run([str(load_exe), "1000", "0.5", "0.0"], capture_output=True, text=True,
                                     check=True, timeout=20).stdout)
    assert busy["duty"] == 0.5 and 0.2 < busy["cpu_share"] <= 1.0
    assert idle["duty"] == 0.0 and idle["cpu_share"] < 0.1


def test_cpu_time_of_a_process_from_proc_is_its_own_process_time():
    t0 = time.process_time()
    end = time.process_time() + 0.2
    while time.process_time() < end:
        pass
    tick = 1.0 / os.sysconf("SC_CLK_TCK")
    assert _cpu_s(os.getpid()) == pytest.approx(time.process_time(), abs=3 * tick + 0.02)
    assert _cpu_s(os.getpid()) >= t0 - 3 * tick
