"""Loop pacing, period/compute statistics and the OS real-time measures.

Strategies (``[control] timing``):
- ``sleep``: ``time.sleep`` to the next absolute deadline (cheap, coarse:
  Python's sleep overshoots by up to a millisecond on a loaded host);
- ``sleep_spin``: sleep until ``spin_window`` before the deadline, then spin
  on ``perf_counter`` (default: accuracy of a spin loop, CPU of a sleep);
- ``spin``: busy-wait the whole period (best timing, one core at 100 %).

Deadlines are absolute (``t0 + k·T``): a late cycle does not shift the later
ones. A cycle late by less than ``T`` runs at once; after a longer overrun (a
stall) the slots already gone are skipped and the loop waits for the next grid
point, so a stall is one long period, not a burst of back-to-back SYNCs (the
C baselines of ``scripts/bench_loop.py`` do the same). A cycle whose period
exceeds ``deadline_factor·T`` counts as a miss.

Grid phase: Linux fires its scheduler tick at whole multiples of 1/HZ of
CLOCK_MONOTONIC (``perf_counter`` on Linux), and a tick can take the CPU for
tens of µs. A grid started at a random instant can put every few wake-ups into
a tick. With ``phase`` the deadlines sit at ``(k + phase)·T`` of that clock:
for ``T`` dividing 1/HZ (1 kHz with HZ = 100, 250, 1000) ``phase = 0.5`` keeps
every wake-up half a period away from every tick (docs/realtime.md).
"""

from __future__ import annotations

import copy
import csv
import ctypes
import ctypes.util
import math
import os
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cableloop.errors import ConfigError

if TYPE_CHECKING:
    from cableloop.config import ControlSection

__all__ = ["Pacer", "CycleStats", "run_queue_wait", "RunQueueMeter", "process_age", "CpuLatencyHold",
           "apply_realtime", "hold_cpu_latency", "percentiles_us", "rt_share", "spin_limit", "check_rt_budget",
           "check_rt_config", "normal_priority_wait", "FIFO_PRIORITY", "FEEDBACK_WAIT"]

FEEDBACK_WAIT = 0.6
"""share of the period the real-time loop waits after the SYNC for the cycle's FB frames; the
rest is the cycle's compute and the margin before the next SYNC"""


def run_queue_wait() -> float | None:
    """Seconds the calling thread has spent runnable but waiting for a CPU since it started (the
    kernel's accounting, ``/proc/thread-self/schedstat``); None where the kernel does not say.
    Over a run it tells host overload (the loop wanted the CPU and did not get it) from a loop
    that is slow by itself (it computed or slept too long, waiting for nothing)."""
    meter = RunQueueMeter()
    try:
        return meter.read()
    finally:
        meter.close()


class RunQueueMeter:
    """:func:`run_queue_wait` of the thread that made it, cheap enough to read every cycle (one
    ``pread`` of a descriptor kept open, ~2 µs): what attributes each deadline miss to the host
    (the loop was runnable and waited for a CPU) or to the loop itself (it slept or computed)."""

    def __init__(self) -> None:
        try:
            self._fd: int | None = os.open("/proc/thread-self/schedstat", os.O_RDONLY)
        except OSError:
            self._fd = None

    def read(self) -> float | None:
        """s runnable without a CPU since the thread started; None where the kernel does not say."""
        if self._fd is None:
            return None
        try:
            return int(os.pread(self._fd, 128, 0).split()[1]) / 1e9
        except (OSError, ValueError, IndexError):
            return None

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def process_age() -> float | None:
    """Seconds since this process started (the kernel's start time in ``/proc/self/stat``
    against ``CLOCK_BOOTTIME``, so interpreter start-up and imports count); None where the
    kernel does not say."""
    try:
        stat = Path("/proc/self/stat").read_text()
        ticks = int(stat[stat.rindex(")") + 2:].split()[19])  # field 22, starttime
        return time.clock_gettime(time.CLOCK_BOOTTIME) - ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        return None


def percentiles_us(x: np.ndarray | list[float]) -> dict[str, float]:
    """p50/p99/p99.9/max of durations given in s, in µs."""
    a = np.asarray(x, dtype=float) * 1e6
    if a.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "p99_9": float("nan"), "max": float("nan")}
    q = np.percentile(a, [50, 99, 99.9])
    return {"p50": float(q[0]), "p99": float(q[1]), "p99_9": float(q[2]), "max": float(a.max())}


@dataclass
class CycleStats:
    """Per-cycle periods and compute times (s), and deadline misses."""

    period: float
    deadline_factor: float
    periods: list[float] = field(default_factory=list)
    computes: list[float] = field(default_factory=list)
    sends: list[float] = field(default_factory=list)  # cycle start → CMD handed to the bus (wall)
    starts: list[float] = field(default_factory=list)  # each cycle's start on the controller's clock (s)
    misses: int = 0
    miss_excess: float = 0.0
    """s, Σ (period - T) over the missed periods: the time the misses lost"""
    miss_wait: float | None = None
    """s, the loop's run-queue wait within the missed periods (None: not metered,
    :class:`RunQueueMeter`): the host's share of :attr:`miss_excess`"""
    late_feedback: int = 0
    # longest wake-up → compute start (s, the controller's clock): a stall inside a cycle (in the
    # send or the feedback wait) that ends the run before the next wake-up shows in no period.
    # Over the whole run, in the windowed summary too (one running max, no per-cycle list).
    wake_to_compute_max: float = 0.0
    # longest wake-up → end of the cycle's work (its compute done, or the e-stop raised in it):
    # a stall inside the compute that ends the run in the same cycle shows here and nowhere else.
    wake_to_end_max: float = 0.0

    def add_period(self, period: float | None, wait: float | None = None) -> bool:
        """Record one cycle's period (None: the first) and the loop's run-queue wait within it
        (None: not metered); True if it missed its deadline."""
        if period is None:
            return False
        self.periods.append(period)
        if period > self.deadline_factor * self.period:
            self.misses += 1
            self.miss_excess += period - self.period
            if wait is not None:
                self.miss_wait = (self.miss_wait or 0.0) + wait
            return True
        return False

    def write_csv(self, path: str | Path) -> None:
        """Per cycle: start (s, the controller's clock: CLOCK_MONOTONIC in real time, to line up
        with kernel traces), period (s; empty for the first), compute and SYNC send times (s)."""
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["cycle", "t_s", "period_s", "compute_s", "sync_send_s"])
            periods: list[float | None] = [None, *self.periods]
            cols: tuple[list[float] | list[float | None], ...] = (self.starts, periods, self.computes, self.sends)
            for k in range(max(len(c) for c in cols)):
                w.writerow([k] + [repr(x[k]) if k < len(x) and x[k] is not None else "" for x in cols])

    def tail(self, window: int) -> CycleStats:
        """A copy holding the last ``window`` cycles (what an observer may keep and read later)."""
        out = copy.copy(self)
        out.starts, out.periods = self.starts[-window:], self.periods[-window:]
        out.computes, out.sends = self.computes[-window:], self.sends[-window:]
        return out

    def summary(self, window: int | None = None) -> dict[str, float]:
        """Percentiles over all cycles, or the last ``window`` (telemetry: bounded cost)."""
        periods = self.periods[-window:] if window else self.periods
        computes = self.computes[-window:] if window else self.computes
        per = percentiles_us(periods)
        err = percentiles_us(np.abs(np.asarray(periods) - self.period)) if periods else per
        comp = percentiles_us(computes)
        send = percentiles_us(self.sends[-window:] if window else self.sends)
        return {"sync_send_p50_us": send["p50"], "sync_send_p99_us": send["p99"],
                "period_p50_us": per["p50"], "period_p99_us": per["p99"], "period_max_us": per["max"],
                "period_error_p50_us": err["p50"], "period_error_p99_us": err["p99"],
                "period_error_p99_9_us": err["p99_9"], "period_error_max_us": err["max"],
                "compute_p50_us": comp["p50"], "compute_p99_us": comp["p99"], "compute_max_us": comp["max"],
                "wake_to_compute_max_us": 1e6 * self.wake_to_compute_max,
                "wake_to_end_max_us": 1e6 * self.wake_to_end_max}


YIELD_EVERY = 1e-4  # s: GIL hand-over interval while spinning
YIELD_GUARD = 1.5e-4  # s: no hand-over this close to the deadline


class Pacer:
    """Wait for absolute deadlines ``t0 + k·period`` with one of the strategies."""

    def __init__(self, period: float, strategy: str = "sleep_spin", spin_window: float = 0.0015,
                 clock: Callable[[], float] = time.perf_counter, phase: float | None = None,
                 around_wait: tuple[Callable[[], None], Callable[[], None]] | None = None) -> None:
        """``phase`` (fraction of ``period``, [0, 1]): deadlines at ``(k + phase)·period`` of
        ``clock``; None: ``start()`` + ``k·period`` (whatever instant start() is called).
        ``around_wait``: (called before each wait, called after each wake-up, once the wake-up
        time is taken), e.g. :func:`normal_priority_wait`'s pair."""
        if strategy not in ("sleep", "sleep_spin", "spin"):
            raise ValueError(f"control.timing: expected sleep, sleep_spin or spin, got {strategy!r}")
        if phase is not None and not 0.0 <= phase <= 1.0:
            raise ValueError(f"control.grid_phase: expected a number in [0, 1], got {phase!r}")
        self.period, self.strategy, self.spin_window, self.clock = period, strategy, spin_window, clock
        self.phase = phase
        self.around_wait = around_wait
        self.t0: float | None = None
        self.k = 0
        self.skipped = 0  # grid slots skipped after overruns of more than one period

    def start(self) -> float:
        """Begin the grid; returns the first wake-up (now, or the first grid point of ``phase``)."""
        now = self.clock()
        if self.phase is None:
            self.t0, self.k = now, 0
            return now
        T = self.period
        self.t0 = (math.ceil(now / T - self.phase) + self.phase) * T  # the first grid point >= now
        self.k = -1
        return self.wait()

    def wait(self) -> float:
        """Block until the next deadline; returns the wake-up time."""
        if self.around_wait is None:
            return self._wait()
        before, after = self.around_wait
        before()
        try:
            return self._wait()
        finally:
            after()

    def _wait(self) -> float:
        assert self.t0 is not None, "call start() first"
        self.k += 1
        deadline = self.t0 + self.k * self.period
        clock = self.clock
        late = clock() - deadline
        if late >= self.period:  # a stall: skip the slots that went by, keep the grid's phase
            jump = int(late // self.period) + 1
            self.k += jump
            self.skipped += jump
            deadline += jump * self.period
        if self.strategy == "sleep":
            dt = deadline - clock()
            if dt > 0:
                time.sleep(dt)
            return clock()
        if self.strategy == "sleep_spin":
            dt = deadline - clock() - self.spin_window
            if dt > 0:
                time.sleep(dt)
        # Spin; until YIELD_GUARD before the deadline, hand the GIL to other threads (telemetry's
        # worker) every YIELD_EVERY, so they run in this idle time and not during the cycle's work.
        guard = deadline - YIELD_GUARD
        next_yield = clock() + YIELD_EVERY
        while (now := clock()) < deadline:
            if now < guard and now >= next_yield:
                time.sleep(0)
                next_yield = clock() + YIELD_EVERY
        return now


RT_RUNTIME = "/proc/sys/kernel/sched_rt_runtime_us"
RT_PERIOD = "/proc/sys/kernel/sched_rt_period_us"


def rt_share(runtime: str = RT_RUNTIME, period: str = RT_PERIOD) -> float | None:
    """Share of each ``sched_rt_period_us`` that real-time tasks may run on a CPU before the
    kernel throttles them (``sched_rt_runtime_us / sched_rt_period_us``; Linux default
    950000 / 1000000); None if throttling is off (-1) or the files are missing."""
    try:
        rt, per = int(Path(runtime).read_text()), int(Path(period).read_text())
    except (OSError, ValueError):
        return None
    return None if rt < 0 or per <= 0 else rt / per


def spin_limit(period: float, share: float) -> float:
    """Longest spin window (s) a SCHED_FIFO loop of ``period`` may have under RT throttling of
    ``share``: half the period is kept for the cycle's own work (SYNC, feedback, compute), the
    spin must fit in the rest of the budget: ``(share - 1/2)·period`` (450 µs at 1 kHz)."""
    return max(0.0, (share - 0.5) * period)


def check_rt_budget(realtime: bool, strategy: str, spin_window: float, period: float,
                    share: float | None, wait_policy: str = "fifo") -> None:
    """ConfigError if a SCHED_FIFO loop would spin into the kernel's RT throttling.

    A SCHED_FIFO task runnable for more than ``share`` of a second is stopped by the kernel
    until that second ends (with the Linux default of 95 %: up to 50 ms once a second, as
    long as the nodes' watchdog): refused before anything moves (docs/realtime.md)."""
    if not realtime or share is None or wait_policy == "other":
        return  # not FIFO, not throttled, or the wait runs at SCHED_OTHER
    how = f"the kernel's RT throttling (kernel.sched_rt_runtime_us = {share:.0%} of kernel.sched_rt_period_us)"
    fix = (f"set control.timing = \"sleep_spin\" with control.spin_window <= {spin_limit(period, share):.6g} s, "
           "or control.wait_policy = \"other\" (wait at SCHED_OTHER, work at SCHED_FIFO), "
           "or control.realtime = false, or on a dedicated machine turn the throttling off "
           "(sysctl kernel.sched_rt_runtime_us=-1)")
    if strategy == "spin":
        raise ConfigError(f"control.timing = \"spin\" with control.realtime = true: a SCHED_FIFO loop that spins "
                          f"all the time is stopped by {how} for up to "
                          f"{(1 - share) * 1e3:.0f} ms each second; {fix}")
    if strategy == "sleep_spin" and spin_window > spin_limit(period, share):
        raise ConfigError(f"control.spin_window = {spin_window:g} s with control.realtime = true: the SCHED_FIFO loop "
                          f"would spin {min(spin_window / period, 1):.0%} of each {period * 1e3:g} ms period and "
                          f"{how} stops it for up to {(1 - share) * 1e3:.0f} ms each second; {fix}")


def check_rt_config(control: ControlSection) -> float | None:
    """:func:`check_rt_budget` for a ``[control]`` section on this machine's throttling
    (``rt_share()``), which it returns: the one check ``run`` and ``run --dry-run`` share."""
    share = rt_share()
    check_rt_budget(control.realtime, control.timing, control.spin_window, control.period, share,
                    control.wait_policy)
    return share


FIFO_PRIORITY = 50  # SCHED_FIFO priority of the loop


def normal_priority_wait(priority: int = FIFO_PRIORITY) -> tuple[Callable[[], None], Callable[[], None]] | None:
    """The ``around_wait`` pair of a SCHED_FIFO loop that waits at SCHED_OTHER
    (``[control] wait_policy = "other"``): it drops to SCHED_OTHER before each wait and
    takes SCHED_FIFO ``priority`` back at the wake-up, so the wait (a spin included) does not
    count against the kernel's RT throttling while the cycle's work keeps FIFO. The price:
    while it waits, another task on its CPU shares the CPU with it (pin it where nothing
    else runs). None if this process is not SCHED_FIFO (nothing to drop)."""
    if os.sched_getscheduler(0) != os.SCHED_FIFO:
        return None
    other, fifo = os.sched_param(0), os.sched_param(priority)

    def before() -> None:
        os.sched_setscheduler(0, os.SCHED_OTHER, other)

    def after() -> None:
        os.sched_setscheduler(0, os.SCHED_FIFO, fifo)

    return before, after


def apply_realtime(enable: bool, cpu: int | None = None, priority: int = FIFO_PRIORITY) -> list[str]:
    """Pin to ``cpu`` (whenever it is set), then with ``enable`` try ``SCHED_FIFO`` and
    ``mlockall``; returns one message per measure saying what was done or why not (never
    raises: a lab PC without the rights still runs, and says so)."""
    msgs: list[str] = []
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
            msgs.append(f"pinned to CPU {cpu}")
        except (AttributeError, OSError) as e:
            msgs.append(f"CPU affinity to {cpu} failed ({e})")
    if not enable:
        return msgs + ["SCHED_FIFO and mlockall off ([control] realtime = false)"]
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        msgs.append(f"SCHED_FIFO priority {priority}")
    except (AttributeError, PermissionError, OSError) as e:
        msgs.append(f"SCHED_FIFO not available ({e}); needs root or CAP_SYS_NICE / rtprio in limits.conf")
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        MCL_CURRENT, MCL_FUTURE = 1, 2
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            raise OSError(ctypes.get_errno(), os.strerror(ctypes.get_errno()))
        msgs.append("mlockall(MCL_CURRENT|MCL_FUTURE)")
    except OSError as e:
        msgs.append(f"mlockall failed ({e}); raise RLIMIT_MEMLOCK (ulimit -l)")
    return msgs


CPU_DMA_LATENCY = "/dev/cpu_dma_latency"


@dataclass
class CpuLatencyHold:
    """An open PM QoS CPU-latency request: in force until ``release()`` (or the process ends)."""

    fd: int | None
    message: str

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def hold_cpu_latency(us: int | None, path: str = CPU_DMA_LATENCY) -> CpuLatencyHold:
    """Ask the kernel to keep every CPU's wake-up latency <= ``us`` µs while the hold is open.

    Linux's PM QoS interface: write the value (s32, µs) to ``/dev/cpu_dma_latency`` and keep
    the file open (closing it withdraws the request; cyclictest does the same). The cpuidle
    governor then skips idle states slower than that; at 0 an idle CPU polls instead of
    halting. In a VM that matters most: a halted vCPU is woken by the hypervisor, an order
    of magnitude slower than a polling one (docs/benchmarks/realtime.md).
    Costs: idle CPUs spin (power, and host CPU in a VM). Never raises: says what it did."""
    if us is None:
        return CpuLatencyHold(None, "CPU wake-up latency: kernel default ([control] cpu_dma_latency unset)")
    try:
        fd = os.open(path, os.O_WRONLY)
    except OSError as e:
        return CpuLatencyHold(None, f"{path} not available ({e}); needs root or write access to it")
    try:
        os.write(fd, struct.pack("i", int(us)))
    except OSError as e:
        os.close(fd)
        return CpuLatencyHold(None, f"{path}: writing {us} µs failed ({e})")
    return CpuLatencyHold(fd, f"CPU wake-up latency held at {us} µs ({path})"
                              + (": idle CPUs poll instead of halting" if us == 0 else ""))
