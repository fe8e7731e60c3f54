"""A whole run: wait for the nodes, enable, approach, run the plan, stop, disable.

The phases are the same on hardware and in HIL; a *driver* supplies time:
:class:`RealtimeDriver` paces the wall clock (``Pacer``) and waits for the
feedback up to a deadline; :class:`LockstepDriver` pumps an in-process
simulator between SYNC and collect (deterministic, faster than real time).

Phases and their safe ends:
1. all nodes READY with fresh heartbeats (``enable_timeout``) — else refuse
   (nothing was enabled);
2. NODE_CTRL enable, then cycles in HOLD mode (the watchdog is fed from the
   first cycle) until all nodes are ENABLED and the estimator is initialised;
3. if the estimate is more than 1 mm from the plan's start, a quintic approach
   move is prepended (and pre-flight checked);
4. FORCE mode: the plan, with the tension guard; Ctrl-C / SIGTERM trips the
   guard, so the plan runs down smoothly to a stop;
5. HOLD for ``hold_after``, NODE_CTRL disable → READY (safe state).
Any :class:`SafetyStop` or bus fault → ESTOP frame → nodes FAULT/ESTOP (safe).
"""

from __future__ import annotations

import logging
import time
from typing import Callable, Iterable, Protocol

import numpy as np

from cableloop.errors import EXIT_NODES, CableloopError
from controller.loop import Controller
from controller.preflight import preflight, require_feasible
from controller.safety import EstopReason, SafetyStop
from controller.timing import Pacer
from controller.trajectory import Quintic, Sequence
from firmware_iface.master import BusFault
from firmware_iface.states import Mode, State

__all__ = ["Driver", "RealtimeDriver", "LockstepDriver", "run_session", "fan_out_events", "NodesNotReady"]

log = logging.getLogger(__name__)


class NodesNotReady(CableloopError):
    """The nodes did not reach READY/ENABLED; nothing was moved."""

    exit_code = EXIT_NODES


class Driver(Protocol):
    def wait_next(self) -> float | None:
        """Wait for the next cycle; the wake-up instant on the controller's clock, or None."""
        ...

    def exchange(self, ctrl: Controller) -> None: ...

    def idle(self, ctrl: Controller, until: Callable[[], bool], timeout: float) -> bool: ...


class RealtimeDriver:
    """Wall-clock pacing; feedback is awaited until ``feedback_wait`` (s) after the SYNC."""

    def __init__(self, pacer: Pacer, feedback_wait: float) -> None:
        self.pacer, self.feedback_wait = pacer, feedback_wait
        self.started = False

    def wait_next(self) -> float:
        if not self.started:
            self.started = True
            return self.pacer.start()
        return self.pacer.wait()

    def exchange(self, ctrl: Controller) -> None:
        ctrl.master.collect(ctrl.master.clock() + self.feedback_wait)

    def idle(self, ctrl: Controller, until: Callable[[], bool], timeout: float) -> bool:
        try:
            ctrl.master.wait_for(until, timeout, "nodes")
            return True
        except TimeoutError:
            return False


class LockstepDriver:
    """In-process simulator pumped after each SYNC; records the ground truth per cycle."""

    def __init__(self, sim, frame_wait: float = 0.0,
                 stalls: Iterable[tuple[float, float]] = (),
                 late_syncs: Iterable[tuple[float, float]] = ()) -> None:  # sim: hil_sim.sim.Simulator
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

    def wait_next(self) -> None:
        time.sleep(0)  # between cycles: other threads (telemetry's worker) run here, not mid-cycle
        while self.stalls and self.sim.plant.t >= self.stalls[0][0]:
            self.sim.idle_step(self.stalls.pop(0)[1])
        if self.late_syncs and self.sim.plant.t >= self.late_syncs[0][0]:
            wake = self.sim.plant.t
            self.sim.idle_step(self.late_syncs.pop(0)[1])
            return wake
        return None  # the controller reads its (simulated) clock

    def exchange(self, ctrl: Controller) -> None:
        sim = self.sim
        before = sim.stats.frames_in
        end = time.monotonic() + max(self.frame_wait, 0.05)
        while sim.stats.frames_in == before and time.monotonic() < end:  # the CMD (any bus latency)
            sim.step(timeout=0.002)
        while sim.step(0.0):  # and anything queued behind it
            pass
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
        tr = sim.truth()
        self.truth_p.append(tr.p)
        self.min_tension = min(self.min_tension, tr.min_tension)
        if self.on_truth is not None:
            self.on_truth(tr)

    def idle(self, ctrl: Controller, until: Callable[[], bool], timeout: float) -> bool:
        """Simulated time passes in 1 ms steps (``timeout`` in simulated s) until ``until()``."""
        for _ in range(int(round(timeout / 1e-3))):
            self.sim.idle_step(1e-3)
            ctrl.master.drain()
            if until():
                return True
        return until()


def fan_out_events(on_event: Callable[[str, dict], None] | None, tel, clock: Callable[[], float]
                   ) -> Callable[[str, dict], None]:
    """One controller event callback feeding the caller's and the telemetry's (either may be None)."""
    def events(kind: str, info: dict) -> None:
        if on_event is not None:
            on_event(kind, info)
        if tel is not None:
            tel.event(kind, info, clock())
    return events


def _cycle(ctrl: Controller, driver: Driver) -> None:
    ctrl.sync(driver.wait_next())
    driver.exchange(ctrl)
    ctrl.compute()


def run_session(ctrl: Controller, driver: Driver, stop_requested: Callable[[], int] = lambda: 0,
                max_cycles: int | None = None) -> None:
    """Run every phase; returns normally after a clean stop or an e-stop (see ``ctrl.estop``).

    ``stop_requested()``: how many stop requests (signals) arrived: 1 runs the plan
    down smoothly, 2 or more e-stop at once."""
    m, c = ctrl.master, ctrl.cfg.control
    fresh = lambda: not m.stale_nodes()  # noqa: E731
    if not driver.idle(ctrl, lambda: (m.all_in(State.READY) and fresh()) or bool(m.faults()), c.enable_timeout):
        states = {i: v.state.name for i, v in m.nodes.items()}
        raise NodesNotReady(f"nodes not READY within enable_timeout {c.enable_timeout:g} s: {states}; "
                            "check power, wiring, node ids and the bus (cableloop can monitor)")
    if m.faults():
        raise NodesNotReady(f"node(s) in FAULT before enable: { {i: f.name for i, f in m.faults().items()} }; "
                            "find the cause, then clear the fault (NODE_CTRL clear_fault)")
    cycles = 0
    try:
        m.enable()
        ctrl.on_event("enable", {})
        ctrl.mode = Mode.HOLD
        t_end = time.monotonic() + c.enable_timeout
        while not (m.all_in(State.ENABLED) and ctrl.ekf.initialised):
            if time.monotonic() > t_end:
                states = {i: v.state.name for i, v in m.nodes.items()}
                raise SafetyStop(EstopReason.NODE_FAULT, f"nodes not ENABLED with feedback within "
                                                         f"{c.enable_timeout:g} s: {states}")
            _cycle(ctrl, driver)
            cycles += 1
        start = ctrl.traj.sample(0.0).p
        gap = float(np.linalg.norm(ctrl.ekf.p - start))
        if gap > 1e-3:
            move = Quintic(ctrl.ekf.p.copy(), start, max(0.5, gap / 0.05))
            rep = preflight(ctrl.mech, c, move)
            require_feasible(rep)
            ctrl.traj = Sequence([move, ctrl.traj])
            ctrl.on_event("approach", {"from": ctrl.ekf.p.tolist(), "distance": gap, "duration": move.duration})
        ctrl.start_force()
        interrupted = False
        while not ctrl.finished:
            if stop_requested() >= 2:
                raise SafetyStop(EstopReason.INTERRUPTED, "second stop request")
            if stop_requested() and not interrupted:
                interrupted = True
                ctrl.guard.tripped_at = ctrl.tau
                ctrl.on_event("interrupted", {"tau": ctrl.tau})
                log.warning("stop requested: running the plan down to a stop")
            _cycle(ctrl, driver)
            cycles += 1
            if max_cycles is not None and cycles >= max_cycles:
                break
        ctrl.mode = Mode.HOLD
        for _ in range(int(round(c.hold_after * c.rate))):
            _cycle(ctrl, driver)
        m.disable()
        ctrl.on_event("disable", {})
        driver.idle(ctrl, lambda: m.all_in(State.READY), c.enable_timeout)
    except SafetyStop as stop:
        ctrl.do_estop(stop)
        driver.idle(ctrl, lambda: m.all_in(State.FAULT), 0.2)
    except BusFault as e:
        ctrl.do_estop(SafetyStop(EstopReason.BUS_FAULT, str(e)))
        try:
            driver.idle(ctrl, lambda: m.all_in(State.FAULT), 0.2)
        except BusFault:
            pass
