"""The HIL's lockstep driver: the in-process simulator pumped between SYNC and collect.

Deterministic and faster than real time: the controller's clock is the simulator's,
and each cycle's physics runs when the CMD (the SYNC) reaches the simulated nodes.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from cableloop.controller.loop import Controller
from cableloop.hil_sim.sim import Simulator

__all__ = ["LockstepDriver", "fan_out_events"]


class LockstepDriver:
    """In-process simulator pumped after each SYNC; records the ground truth per cycle."""

    def __init__(self, sim: Simulator, frame_wait: float = 0.0,
                 stalls: Iterable[tuple[float, float]] = (),
                 late_syncs: Iterable[tuple[float, float]] = ()) -> None:
        """``frame_wait`` (s, wall): how long to wait for frames after pumping the simulator;
        0 for the in-process bus (delivery is synchronous), a few ms on a kernel bus.
        ``stalls``: ``(at, duration)`` pairs (s, simulated): the controller stalls once the
        clock passes ``at``: ``duration`` passes with no SYNC (the nodes hold their last
        command, their watchdogs run), as a descheduled controller process would.
        ``late_syncs``: ``(at, delay)`` pairs (s, simulated): the first cycle to wake once the
        clock passes ``at`` wakes on time, then loses the CPU for ``delay`` before its SYNC
        goes out (a preemption between the pacer's wake-up and the send)."""
        self.sim = sim
        self.frame_wait = frame_wait
        self.stalls = sorted(stalls)
        self.late_syncs = sorted(late_syncs)
        self.truth_p: list[np.ndarray] = []
        self.min_tension = float("inf")
        self.on_truth: Callable[[object], None] | None = None

    def wait_next(self) -> float | None:
        if threading.active_count() > 1:
            time.sleep(0)  # between cycles: other threads (telemetry's worker) run here, not mid-cycle
        while self.stalls and self.sim.now >= self.stalls[0][0]:
            self.sim.idle_step(self.stalls.pop(0)[1])
        if self.late_syncs and self.sim.now >= self.late_syncs[0][0]:
            wake = self.sim.now
            self.sim.idle_step(self.late_syncs.pop(0)[1])
            return wake
        return None  # the controller reads its (simulated) clock

    def exchange(self, ctrl: Controller) -> None:
        sim = self.sim
        sim.pump(max(self.frame_wait, 0.05))  # the CMD (any bus latency) and anything queued behind it
        m = ctrl.master
        if self.frame_wait <= 0 or all(v.feedback_cycle == m.cycle for v in m.nodes.values()):
            m.drain()  # in-process bus: whatever the nodes sent is queued already
        else:
            # A bus with latency: wait for the FB frames, in wall time (the clock is simulated).
            end = time.monotonic() + self.frame_wait
            while not all(v.feedback_cycle == m.cycle for v in m.nodes.values()) and time.monotonic() < end:
                msg = m.bus.recv(timeout=0.001)
                if msg is not None:
                    m.handle(msg)
            m.drain()
        if self.on_truth is None:
            p, t_min = sim.pose()
        else:
            tr = sim.truth()
            p, t_min = tr.p, tr.min_tension
            self.on_truth(tr)
        self.truth_p.append(p)
        if t_min < self.min_tension:
            self.min_tension = t_min

    def idle(self, ctrl: Controller, until: Callable[[], bool], timeout: float) -> bool:
        """Simulated time passes in 1 ms steps (``timeout`` in simulated s) until ``until()``."""
        for _ in range(int(round(timeout / 1e-3))):
            self.sim.idle_step(1e-3)
            # the plant after the last cycle (a stop's braking) counts in the run's minimum too
            self.min_tension = min(self.min_tension, self.sim.pose()[1])
            ctrl.master.drain()
            if until():
                return True
        return until()


def fan_out_events(on_event: Callable[[str, dict], None] | None, tel: Any, clock: Callable[[], float]
                   ) -> Callable[[str, dict], None]:
    """One controller event callback feeding the caller's and the telemetry's (either may be None)."""
    def events(kind: str, info: dict) -> None:
        if on_event is not None:
            on_event(kind, info)
        if tel is not None:
            tel.event(kind, info, clock())
    return events
