"""Controller and simulator together: the embedded HIL run (``cableloop hil``).

Default: both on one in-process virtual bus channel (``LeanVirtualBus``),
lockstep. With ``interface``/``channel`` (e.g. ``socketcan``/``vcan0``) both
open that bus instead; still lockstep, the simulator pumped between SYNC and
collect, so the run is deterministic on any bus.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cableloop.app import compose
from cableloop.app.checks import checked_preflight
from cableloop.app.lockstep import LockstepDriver, fan_out_events
from cableloop.config import Config, TelemetrySection
from cableloop.controller.loop import Controller
from cableloop.controller.preflight import PreflightReport, require_feasible
from cableloop.controller.session import run_session
from cableloop.controller.summary import summarise
from cableloop.controller.timing import process_age
from cableloop.controller.trajectory import Sinusoid, Trajectory
from cableloop.firmware_iface.bus import BusChoice, open_link, resolve_bus
from cableloop.firmware_iface.canlog import TapBus
from cableloop.hil_sim.sim import Simulator

__all__ = ["HilResult", "run_hil"]

_channels = itertools.count()


@dataclass
class HilResult:
    summary: dict[str, Any]
    preflight: PreflightReport
    controller: Controller
    simulator: Simulator
    truth_p: np.ndarray


SETTLE_MAX = 1.0
"""s (simulated): how long the plant may take to come to rest after the session"""


def _settle(sim: Any, driver: LockstepDriver) -> float:
    """After the session the plant runs on (the nodes' safe state braking it, or holding it)
    until it is at rest, so that the summary's slack events and minimum tension cover the
    stop itself; returns the simulated time it took (s, at most ``SETTLE_MAX``)."""
    t0 = sim.now
    while sim.now - t0 < SETTLE_MAX:
        sim.idle_step(1e-3)
        tr = sim.truth()
        driver.min_tension = min(driver.min_tension, tr.min_tension)
        if float(np.linalg.norm(tr.v)) < 1e-4 and all(not n.applies_force for n in sim.nodes):
            break
    return sim.now - t0


def run_hil(cfg: Config | compose.Rig, traj: Trajectory, *, force: bool = False, faults: tuple[str, ...] = (),
            interface: str | None = None, channel: str | None = None, can_log: str | Path | None = None,
            max_cycles: int | None = None, on_event: Callable[[str, dict], None] | None = None,
            on_cycle: Callable[[Controller, Any], None] | None = None,
            telemetry: TelemetrySection | None = None,
            stalls: tuple[tuple[float, float], ...] = (),
            late_syncs: tuple[tuple[float, float], ...] = (), choice: BusChoice | None = None,
            can_log_max_bytes: int = 0) -> HilResult:
    """Pre-flight ``traj`` (refused with InfeasibleError unless ``force``), then run it in HIL.
    ``stalls``: ``(at, duration)`` (s, simulated) controller stalls; ``late_syncs``:
    ``(at, delay)`` preemptions between a cycle's wake-up and its SYNC (``LockstepDriver``)."""
    rig = cfg if isinstance(cfg, compose.Rig) else compose.build(cfg)
    cfg = rig.cfg
    rep = checked_preflight(rig.mech, cfg.control, traj)
    require_feasible(rep, force)
    iface = resolve_bus(cfg.can, interface, channel, choice, use_python_can_config=False).interface
    if iface == "virtual" and channel is None and (choice is None or choice.channel is None):
        channel = f"cableloop-hil-{os.getpid()}-{next(_channels)}"  # private in-process channel
    # In-process by design: python-can's own configuration (~/.canrc) never sends a HIL run to a
    # real bus; only the command line's choice does.
    stack = contextlib.ExitStack()  # closes, last opened first, whatever was opened
    try:
        sim_bus = open_link(cfg.can, interface, channel, choice=choice, use_python_can_config=False).bus
        stack.callback(sim_bus.shutdown)
        link = open_link(cfg.can, interface, channel, choice=choice, use_python_can_config=False)
        stack.callback(link.bus.shutdown)
        # Pumped by the driver, in this thread: a slow cycle (GC, a VM stall) is not a dead controller.
        sim = compose.simulator(rig, sim_bus, mode="lockstep", extra_faults=faults, wall_fallback=False,
                                fd=link.fd)

        def clock() -> float:
            """The simulated clock every part of the rig shares (the CAN log's stamps too)."""
            return sim.now

        ctl_bus = TapBus(link.bus, can_log, clock=clock, max_bytes=can_log_max_bytes)
        stack.callback(ctl_bus.shutdown)
        master = compose.master(rig, ctl_bus, link, clock)
        tel = compose.open_telemetry(rig, telemetry, "hil", stack)
        events = fan_out_events(on_event, tel, clock)
        ctrl = compose.controller(rig, master, traj, clock=clock, on_event=events)
        driver = LockstepDriver(sim, frame_wait=0.0 if iface == "virtual" else 0.02, stalls=stalls,
                                late_syncs=late_syncs)
        if tel is not None:
            compose.observe(ctrl, tel)
        if on_cycle is not None or tel is not None:
            def _on_truth(tr: Any) -> None:
                if tel is not None:
                    tel.truth_tap(tr)
                if on_cycle is not None:
                    on_cycle(ctrl, tr)

            driver.on_truth = _on_truth
        t0 = sim.now
        wall0 = time.perf_counter()
        startup = process_age()
        stop: list[int] = []
        old = {}
        if threading.current_thread() is threading.main_thread():  # Ctrl-C/SIGTERM: a smooth stop
            old = {sg: signal.signal(sg, lambda *_: stop.append(1)) for sg in (signal.SIGINT, signal.SIGTERM)}
        try:
            run_session(ctrl, driver, stop_requested=lambda: len(stop), max_cycles=max_cycles)
        finally:
            for sg, h in old.items():
                signal.signal(sg, h)
        elapsed = sim.now - t0
        settle = _settle(sim, driver)
        wall = time.perf_counter() - wall0
        truth = np.asarray(driver.truth_p)
        s = summarise(ctrl.outcome(), truth, driver.min_tension, sim.truth().slack_events, ctl_bus.bits, elapsed,
                      cfg.can.bitrate, amplitude=traj.amplitude if isinstance(traj, Sinusoid) else None)
        s["mode"] = "lockstep"
        s["settle_s"] = settle
        s["interrupted"] = bool(stop)
        s["simulated_s"] = elapsed
        s["wall_s"] = wall
        s["real_time_factor"] = elapsed / wall if wall > 0 else None
        s["startup_s"] = startup
        s["sim"] = {"dropped": sim.stats.dropped, "corrupted": sim.stats.corrupted, "delayed": sim.stats.delayed,
                    "node_faults": dict(sim.stats.node_faults),
                    "node_states": {n.node: n.state.name for n in sim.nodes}, "node_impl": sim.node_impl}
        s["preflight"] = rep.as_dict()
        s["bus"] = {"interface": iface, "fd": link.fd}
        if can_log is not None:
            s["can_log"] = ctl_bus.log_summary(can_log)
        if tel is not None:
            tel.summary(s, sim.now)
            tel.close()  # the queue drained and no query answered after the counts are read
            s["telemetry"] = {"published": tel.published, "dropped": tel.dropped, "robot": tel.robot,
                              "queries_answered": tel.queries_answered}
        return HilResult(s, rep, ctrl, sim, truth)
    finally:
        stack.close()

