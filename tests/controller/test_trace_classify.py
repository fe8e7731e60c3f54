"""scripts/trace_late_wakes.py: late wake-ups classified against a synthetic kernel trace."""

from __future__ import annotations

import sys

import numpy as np

from tests.conftest import ROOT

sys.path.insert(0, str(ROOT / "scripts"))
from trace_late_wakes import classify  # noqa: E402

T, PHASE = 1e-3, 0.5


def test_late_wakes_with_and_without_guest_events():
    k = np.arange(3000)
    starts = (k + 100000 + PHASE) * T + 1e-7  # on the grid, 0.1 µs after each deadline
    starts[2000] += 40e-6  # late, and the guest ran a softirq just before: a guest event
    starts[2500] += 60e-6  # late, nothing in the guest: the host
    starts[2700] += 3e-6  # below the 5 µs threshold
    d1 = (2000 + 100000 + PHASE) * T
    trace = "\n".join([
        "# tracer: nop",
        f"          <idle>-0       [001] ..s1. {d1 - 20e-6:.6f}: softirq_entry: vec=3 [action=NET_RX]",
        f"          python-77      [001] d..2. {d1 - 500e-6:.6f}: sched_switch: prev_comm=python ==> next",  # outside
    ])
    r = classify(starts, T, PHASE, trace, late_us=5.0)
    assert r["late_wakes"] == 2 and r["with_no_guest_event"] == 1
    assert r["events_near_late_wakes"] == {"softirq_entry vec=3": 1}
    assert abs(r["late_p50_us"] - 50.1) < 1e-3  # median of 40.1 and 60.1 µs
    assert r["trace_events"] == 2
