"""Pacer and cycle statistics with a fake clock (no wall-clock timing asserted)."""

import numpy as np
import pytest

from cableloop.controller.safety import TensionGuard
from cableloop.controller.timing import CycleStats, Pacer, percentiles_us


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        self.t += 1e-6  # every read costs 1 µs: spinning advances time
        return self.t


def _fake_pacer(monkeypatch, strategy: str, **kw) -> tuple[FakeClock, Pacer]:
    """A 1 kHz Pacer on a fake clock whose ``time.sleep`` advances that clock."""
    clk = FakeClock()
    monkeypatch.setattr("time.sleep", lambda dt: setattr(clk, "t", clk.t + dt))
    return clk, Pacer(1e-3, strategy, spin_window=2e-4, clock=clk, **kw)


@pytest.mark.parametrize("strategy", ["spin", "sleep_spin", "sleep"])
def test_pacer_hits_absolute_deadlines(strategy, monkeypatch):
    clk, p = _fake_pacer(monkeypatch, strategy)
    t0 = p.start()
    clk.t += 1.3e-3  # a cycle overran by 0.3 T: the next one runs at once, the grid does not shift
    wakes = [p.wait() for _ in range(4)]
    assert wakes[0] - t0 == pytest.approx(1.3e-3, abs=5e-6)
    for k, w in enumerate(wakes[1:], start=2):
        assert w - t0 == pytest.approx(k * 1e-3, abs=5e-6)
    assert p.skipped == 0


@pytest.mark.parametrize("strategy", ["spin", "sleep_spin", "sleep"])
def test_pacer_skips_the_slots_a_stall_took(strategy, monkeypatch):
    clk, p = _fake_pacer(monkeypatch, strategy)
    t0 = p.start()
    clk.t += 4.6e-3  # a 4.6 T stall: slots 1-4 went by; the loop waits for slot 5, on the grid
    wakes = [p.wait() for _ in range(3)]
    for k, w in zip((5, 6, 7), wakes):
        assert w - t0 == pytest.approx(k * 1e-3, abs=5e-6)
    assert p.skipped == 4


def test_bad_strategy_is_named():
    with pytest.raises(ValueError, match="control.timing"):
        Pacer(1e-3, "busy")


def test_cycle_stats_percentiles_and_misses():
    st = CycleStats(1e-3, deadline_factor=3.0)
    rng = np.random.default_rng(0)
    periods = 1e-3 + rng.exponential(1e-4, 1000)
    periods[::100] = 5e-3
    for p in periods:
        st.add_period(float(p))
    s = st.summary()
    assert st.misses == 10
    assert s["period_p99_us"] == pytest.approx(np.percentile(periods, 99) * 1e6)
    assert s["period_max_us"] == pytest.approx(5000.0)
    assert percentiles_us([])["p50"] != percentiles_us([])["p50"]  # NaN when empty


def test_guard_latches_and_ramps_to_zero():
    g = TensionGuard(margin=1.0, decel=2.0, persist=2)
    g.update(5.0, 1e-3, 0.0)
    assert g.s == 1.0 and g.tripped_at is None
    g.update(0.5, 1e-3, 0.24)
    g.update(5.0, 1e-3, 0.245)  # one cycle below the margin is not a trend
    g.update(0.5, 1e-3, 0.249)
    assert g.tripped_at is None
    g.update(0.5, 1e-3, 0.25)
    assert g.tripped_at == 0.25 and g.s == pytest.approx(0.998) and g.sdot == pytest.approx(-2.0)
    for _ in range(600):
        g.update(10.0, 1e-3, 0.3)  # recovered tension does not re-arm it
    assert g.stopped and g.s == 0.0 and g.sdot == 0.0


def test_timing_log_csv_has_one_row_per_cycle(tmp_path):
    import csv

    st = CycleStats(1e-3, deadline_factor=3.0)
    st.add_period(None)
    for k in range(4):
        if k:
            st.add_period(1e-3 + k * 1e-6)
        st.computes.append(5e-5 + k * 1e-6)
        st.sends.append(2e-5)
        st.starts.append(100.0 + k * 1e-3)
    st.write_csv(tmp_path / "t.csv")
    rows = list(csv.DictReader(open(tmp_path / "t.csv")))
    assert [r["cycle"] for r in rows] == ["0", "1", "2", "3"]
    assert rows[0]["period_s"] == "" and float(rows[3]["period_s"]) == 1e-3 + 3e-6
    assert [float(r["t_s"]) for r in rows] == st.starts
    assert [float(r["compute_s"]) for r in rows] == st.computes
    assert st.summary()["sync_send_p99_us"] == pytest.approx(20.0)


@pytest.mark.parametrize("phase", [0.0, 0.25, 0.5, 1.0])
def test_pacer_grid_phase_puts_wakeups_at_k_plus_phase_periods(phase, monkeypatch):
    clk, p = _fake_pacer(monkeypatch, "sleep_spin", phase=phase)
    clk.t = 12.3456789  # s: an arbitrary instant of CLOCK_MONOTONIC
    T = p.period
    t_start = clk.t
    wakes = [p.start()] + [p.wait() for _ in range(5)]
    assert t_start <= wakes[0] < t_start + T + 5e-6  # the first grid point from now
    for w in wakes:
        frac = (w / T - phase) % 1.0
        assert min(frac, 1.0 - frac) * T < 5e-6  # on the grid, to the fake clock's 1 µs reads
    assert np.allclose(np.diff(wakes), T, atol=5e-6)


def test_pacer_refuses_a_phase_outside_0_1():
    with pytest.raises(ValueError, match="grid_phase"):
        Pacer(1e-3, "spin", phase=1.5)


def test_missed_periods_carry_their_lost_time_and_their_wait():
    from cableloop.controller.timing import CycleStats

    st = CycleStats(1e-3, 3.0)
    for period, wait in [(None, None), (1e-3, 0.0), (5e-3, 4e-3), (2.9e-3, 1e-3), (3.5e-3, None), (1.1e-3, 0.0)]:
        st.add_period(period, wait)
    assert st.misses == 2
    assert st.miss_excess == pytest.approx(4e-3 + 2.5e-3, abs=1e-15)
    assert st.miss_wait == pytest.approx(4e-3)  # the unmetered miss adds no wait
    assert CycleStats(1e-3, 3.0).miss_wait is None


def test_run_queue_meter_reads_what_the_kernel_says():
    """The kept-open descriptor against a fresh read of the same file, from the same thread."""
    from cableloop.controller.timing import RunQueueMeter, run_queue_wait

    m = RunQueueMeter()
    try:
        a = m.read()
        b = run_queue_wait()
        c = m.read()
    finally:
        m.close()
    if b is None:
        pytest.skip("no /proc/thread-self/schedstat here")
    assert a is not None and c is not None and a <= b <= c and c - a < 0.05
    assert m.read() is None  # closed
