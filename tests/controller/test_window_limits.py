"""Deadline-miss and E2E limits are rates (sliding windows of cycles), not lifetime totals."""

from __future__ import annotations

import dataclasses

from hypothesis import given, settings
from hypothesis import strategies as st

from cableloop.app.hil import run_hil
from cableloop.config import load_config
from cableloop.controller.safety import WindowCount
from cableloop.controller.trajectory import Sinusoid
from cableloop.mechanism.frequency import direction_vector
from cableloop.mechanism.geometry import Mechanism
from tests.conftest import CONFIGS


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 50), st.lists(st.tuples(st.integers(0, 30), st.integers(0, 4)), max_size=60))
def test_window_count_matches_a_brute_force_count(window, steps):
    """Against counting every event of the last ``window`` cycles from scratch."""
    w, cycle, log = WindowCount(window), 0, []
    for gap, n in steps:
        cycle += gap
        w.add(cycle, n)
        log.append((cycle, n))
        assert w.expire(cycle) == sum(k for c, k in log if c > cycle - window)


def _cfg(**control):
    cfg = load_config(CONFIGS / "planar.toml")
    return dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, **control))


def _traj(cfg, periods):
    mech = Mechanism.from_sections(cfg.mechanism, cfg.spring)
    return Sinusoid(direction_vector(mech, "centre"), 0.05, 10.0, periods=periods, ramp_periods=1)


def test_misses_spread_out_never_add_up_to_an_estop():
    """A 4 ms stall (one period > 3·T) every 0.25 s: 4 per 1000 cycles, 20 in the run;
    limit 5 per 1000 cycles: a lifetime total would have e-stopped, the rate does not."""
    cfg = _cfg(deadline_miss_limit=5, deadline_miss_window=1000)
    traj = _traj(cfg, periods=7)
    stalls = tuple((0.5 + 0.25 * i, 0.004) for i in range(20))
    s = run_hil(cfg, traj, stalls=stalls).summary
    assert s["deadline_misses"] >= 18  # the run had them (lockstep: on the simulated clock)
    assert s["estop"] is None and s["completed"]


def test_misses_bunched_up_estop():
    """The same stalls every 0.05 s: 20 per 1000 cycles, over the limit of 5 → e-stop,
    within the first few of them."""
    cfg = _cfg(deadline_miss_limit=5, deadline_miss_window=1000)
    traj = _traj(cfg, periods=7)
    stalls = tuple((0.5 + 0.05 * i, 0.004) for i in range(20))
    s = run_hil(cfg, traj, stalls=stalls).summary
    assert s["estop"]["reason"] == "deadline_misses" and "in the last 1000" in s["estop"]["detail"]
    assert s["estop"]["detail"].startswith("6 cycles over")  # acted on the first miss over the limit
    # the controller is still in charge: a controlled stop (category 1), the cables taut
    assert s["estop"]["category"] == 1 and s["estop"]["controlled"] and s["slack_events"] == 0


def test_a_low_e2e_error_rate_is_ridden_through_for_any_length():
    """0.2 % of the nodes' frames corrupted over ~4 s: about 4 rejected per 1000 cycles, some
    16 in all; limit 10 per 1000 cycles: ridden through (a lifetime total of 10 would not)."""
    cfg = _cfg(e2e_error_limit=10, e2e_error_window=1000)
    s = run_hil(cfg, _traj(cfg, periods=5), faults=("corrupt:rate=0.002,dir=from_nodes",)).summary
    e2e = sum(v for k, v in s["rejects"]["controller"].items() if k in ("crc", "dlc", "range", "repeated",
                                                                          "out_of_order"))
    assert e2e > 10, s["rejects"]
    assert s["estop"] is None and s["completed"]
