"""A whole run: wait for the nodes, enable, approach, run the plan, stop, disable.

The phases are the same on hardware and in HIL; a *driver* (:class:`Driver`)
supplies time: :class:`RealtimeDriver` paces the wall clock (``Pacer``) and
waits for the feedback up to a deadline; the HIL's lockstep driver
(:mod:`cableloop.app.lockstep`) pumps an in-process simulator between SYNC and
collect (deterministic, faster than real time).

Phases and their safe ends:
1. all nodes READY with fresh heartbeats (``enable_timeout``) — else refuse
   (nothing was enabled);
2. NODE_CTRL enable (again every 50 ms to the nodes still READY), then cycles in
   HOLD mode (the watchdog is fed from the first cycle) until all nodes are ENABLED
   and the estimator is initialised — else disable and refuse, exit 4 (nothing moved);
3. if the estimate is more than 1 mm from the plan's start, a quintic approach
   move is prepended (and pre-flight checked);
4. FORCE mode: the plan, with the tension guard; Ctrl-C / SIGTERM and the end
   of ``max_cycles`` (``--duration``) trip the guard, so the plan runs down
   smoothly to a stop;
5. HOLD for ``hold_after``, NODE_CTRL disable → READY (safe state).

Stops (IEC 60204-1 categories, :data:`controller.safety.CONTROLLED`): a category-1
reason (tracking, innovation, deadline misses, E2E errors, an unexpected error in a
cycle) runs the plan down to rest under Eq. 10, holds, then sends the ESTOP with the
reason; any other :class:`SafetyStop` or a bus fault → ESTOP frame at once → nodes
FAULT (their safe state, PROTOCOL.md).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np

from cableloop.controller.loop import Controller
from cableloop.controller.preflight import preflight, require_feasible
from cableloop.controller.safety import EstopReason, SafetyStop
from cableloop.controller.timing import Pacer
from cableloop.controller.trajectory import Quintic, Sequence
from cableloop.errors import EXIT_NODES, CableloopError
from cableloop.firmware_iface.master import BusFault
from cableloop.firmware_iface.states import Mode, State

__all__ = ["Driver", "RealtimeDriver", "run_session", "NodesNotReady"]

log = logging.getLogger(__name__)


ENABLE_RETRY = 0.05
"""s between enables to the nodes not yet ENABLED (within ``enable_timeout``)"""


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
        self.feedback_times: list[float] = []
        """s, per cycle whose every FB came: from the SYNC handed to the bus to the last one read
        (the margin the bus, the nodes and this process leave inside ``feedback_wait``)"""

    def wait_next(self) -> float:
        if not self.started:
            self.started = True
            return self.pacer.start()
        return self.pacer.wait()

    def exchange(self, ctrl: Controller) -> None:
        m = ctrl.master
        t0 = m.clock()
        if m.collect(t0 + self.feedback_wait):
            self.feedback_times.append(m.clock() - t0)

    def idle(self, ctrl: Controller, until: Callable[[], bool], timeout: float) -> bool:
        try:
            ctrl.master.wait_for(until, timeout, "nodes")
            return True
        except TimeoutError:
            return False


def _cycle(ctrl: Controller, driver: Driver) -> None:
    ctrl.sync(driver.wait_next())
    driver.exchange(ctrl)
    ctrl.compute()


def _force_cycle(ctrl: Controller, driver: Driver) -> None:
    """A cycle of the plan: an unexpected error in it starts a controlled stop (category 1,
    reason ``session``); a second one while stopping is an ESTOP at once."""
    try:
        _cycle(ctrl, driver)
    except (SafetyStop, BusFault):
        raise
    except Exception as e:
        if ctrl.stopping is not None:
            raise
        log.exception("unexpected error in a control cycle")
        ctrl.begin_controlled_stop(SafetyStop(EstopReason.SESSION, f"{type(e).__name__}: {e}"))


def run_session(ctrl: Controller, driver: Driver, stop_requested: Callable[[], int] = lambda: 0,
                max_cycles: int | None = None) -> None:
    """Run every phase; returns normally after a clean stop or an e-stop (see ``ctrl.estop``).

    ``stop_requested()``: how many stop requests (signals) arrived: 1 runs the plan
    down smoothly, 2 or more e-stop at once."""
    m, c = ctrl.master, ctrl.control
    def ready() -> bool:
        return (m.all_in(State.READY) and not m.stale_nodes()) or bool(m.faults())

    if not driver.idle(ctrl, ready, c.enable_timeout):
        states = {i: v.state.name for i, v in m.nodes.items()}
        if all(v.last_status is None for v in m.nodes.values()):
            raise NodesNotReady(f"nodes not READY within enable_timeout {c.enable_timeout:g} s: no node answered, "
                                "nothing on this bus sent a STATUS frame (an in-process virtual bus has no nodes: use "
                                "`cableloop hil`, or `cableloop sim` on a shared bus; on hardware check power, wiring, "
                                "node ids and bitrate with `cableloop can monitor`)")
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
        retry = max(1, int(round(ENABLE_RETRY * c.rate)))
        sent = 1
        while not (m.all_in(State.ENABLED) and ctrl.ekf.initialised):
            if time.monotonic() > t_end:
                states = {i: v.state.name for i, v in m.nodes.items()}
                raise NodesNotReady(f"nodes not ENABLED with feedback within enable_timeout {c.enable_timeout:g} s "
                                    f"(enable sent {sent} times): {states}; nothing was moved, the nodes are "
                                    "disabled again")
            _cycle(ctrl, driver)
            cycles += 1
            if cycles % retry == 0:  # a lost or refused enable: again, to the nodes still READY
                for i, v in m.nodes.items():
                    if v.state is State.READY:
                        m.enable(i)
                        sent += 1
        start = ctrl.traj.sample(0.0).p
        gap = float(np.linalg.norm(ctrl.ekf.p - start))
        if gap > 1e-3:
            move = Quintic(ctrl.ekf.p.copy(), start, max(0.5, gap / 0.05))
            rep = preflight(ctrl.mech, c, move)
            require_feasible(rep)
            ctrl.traj = Sequence([move, ctrl.traj])
            ctrl.on_event("approach", {"from": ctrl.ekf.p.tolist(), "distance": gap, "duration": move.duration})
        ctrl.expect_enabled = True
        ctrl.start_force()
        interrupted = False
        while not ctrl.finished:
            if stop_requested() >= 2:
                raise SafetyStop(EstopReason.INTERRUPTED, "second stop request")
            if stop_requested() and not interrupted:
                interrupted = True
                ctrl.guard.trip(ctrl.tau)
                ctrl.on_event("interrupted", {"tau": ctrl.tau})
                log.warning("stop requested: running the plan down to a stop")
            _force_cycle(ctrl, driver)
            cycles += 1
            if max_cycles is not None and cycles >= max_cycles and not interrupted:
                # The run's time is up: a controlled stop, like Ctrl-C (an abrupt HOLD at speed
                # would leave the cables to catch the end-effector).
                interrupted = True
                ctrl.guard.trip(ctrl.tau)
                ctrl.on_event("duration", {"tau": ctrl.tau})
                log.info("run time reached: running the plan down to a stop")
        ctrl.mode = Mode.HOLD
        for _ in range(int(round(c.hold_after * c.rate))):
            _cycle(ctrl, driver)
        if ctrl.stopping is not None:  # category 1 carried out: at rest, now the safe state
            ctrl.stopping.controlled = True
            raise ctrl.stopping
        ctrl.expect_enabled = False
        m.disable()
        ctrl.on_event("disable", {})
        driver.idle(ctrl, lambda: m.all_in(State.READY), c.enable_timeout)
    except SafetyStop as stop:
        ctrl.do_estop(stop)
        driver.idle(ctrl, lambda: m.all_in(State.FAULT), 0.2)
    except CableloopError:
        # Refused before any motion (nodes that would not enable, the approach move's pre-flight):
        # the nodes go back to READY.
        ctrl.expect_enabled = False
        m.disable()
        ctrl.on_event("disable", {})
        driver.idle(ctrl, lambda: m.all_in(State.READY), c.enable_timeout)
        raise
    except Exception as e:  # a defect or an unforeseen condition: never a traceback with the nodes enabled
        log.exception("unexpected error in the session")
        ctrl.do_estop(SafetyStop(EstopReason.SESSION, f"{type(e).__name__}: {e}", category=0))
        driver.idle(ctrl, lambda: m.all_in(State.FAULT), 0.2)
    except BusFault as e:
        ctrl.do_estop(SafetyStop(EstopReason.BUS_FAULT, str(e)))
        try:
            driver.idle(ctrl, lambda: m.all_in(State.FAULT), 0.2)
        except BusFault:
            pass
