"""``cableloop run``: the controller in real time on a bus (hardware or a simulator process)."""

from __future__ import annotations

import contextlib
import gc
import logging
import signal
import time
from pathlib import Path
from typing import Any

from cableloop.config import Config, TelemetrySection
from controller.loop import Controller
from controller.preflight import preflight, require_feasible
from controller.session import RealtimeDriver, fan_out_events, run_session
from controller.summary import summarise
from controller.timing import Pacer, apply_realtime, check_rt_config, hold_cpu_latency, normal_priority_wait
from controller.trajectory import Sinusoid, Trajectory
from firmware_iface.bus import open_bus
from firmware_iface.canlog import TapBus
from firmware_iface.master import BusMaster
from mechanism.geometry import Mechanism

__all__ = ["run_realtime"]

log = logging.getLogger(__name__)


def run_realtime(cfg: Config, traj: Trajectory, *, force: bool = False, interface: str | None = None,
                 channel: str | None = None, can_log: str | Path | None = None,
                 max_cycles: int | None = None, on_event=None,
                 telemetry: TelemetrySection | None = None) -> tuple[dict[str, Any], Controller]:
    """Pre-flight, then run ``traj`` on the bus of ``[can]`` (or the override) at ``[control] rate``.

    SIGINT/SIGTERM run the plan down to a smooth stop, then disable; the GC is
    frozen and disabled during the loop (collected between phases)."""
    mech = Mechanism.from_config(cfg)
    rep = preflight(mech, cfg.control, traj)
    require_feasible(rep, force)
    c = cfg.control
    T = 1.0 / c.rate
    share = check_rt_config(c)
    rt = apply_realtime(c.realtime, c.cpu)
    around = normal_priority_wait() if c.realtime and c.wait_policy == "other" else None
    if c.realtime:
        rt.append("RT throttling: none (kernel.sched_rt_runtime_us = -1 or absent)" if share is None else
                  f"RT throttling at {share:.0%} of each kernel.sched_rt_period_us")
        if around is not None:
            rt.append("waits at SCHED_OTHER, works at SCHED_FIFO (wait_policy = other)")
        elif c.wait_policy == "fifo":
            spin = min(c.spin_window, T) if c.timing == "sleep_spin" else T if c.timing == "spin" else 0.0
            rt.append(f"waits at SCHED_FIFO, spinning at most {spin:g} s per period")
    stop = []
    old = {s: signal.signal(s, lambda *_: stop.append(1)) for s in (signal.SIGINT, signal.SIGTERM)}
    raw = open_bus(cfg.can, interface, channel, own_echoes=True)  # SYNCs timed by the bus: Controller._sync_interval
    bus = TapBus(raw, can_log)
    stack = contextlib.ExitStack()
    latency = hold_cpu_latency(cfg.control.cpu_dma_latency)  # withdrawn when the run ends
    stack.callback(latency.release)
    rt.append(latency.message)
    for m in rt:
        log.info("real-time: %s", m)
    try:
        master = BusMaster(bus, list(cfg.can.node_ids or range(1, mech.n + 1)), cfg.can.heartbeat_timeout,
                           clock=time.perf_counter)
        tel = None
        if telemetry is not None and telemetry.enabled:
            from telemetry.publisher import Telemetry

            tel = Telemetry(cfg, telemetry, role="controller")
            tel.start()
            stack.callback(tel.close)
        ctrl = Controller(cfg, master, traj, clock=time.perf_counter,
                          on_event=fan_out_events(on_event, tel, time.perf_counter))
        if tel is not None:
            ctrl.tap = tel.controller_tap
        driver = RealtimeDriver(Pacer(T, c.timing, c.spin_window, phase=c.grid_phase, around_wait=around), feedback_wait=0.6 * T)
        gc.collect()
        gc.freeze()
        gc.disable()
        t0 = time.perf_counter()
        try:
            run_session(ctrl, driver, stop_requested=lambda: len(stop), max_cycles=max_cycles)
        finally:
            gc.enable()
        elapsed = time.perf_counter() - t0
        s = summarise(ctrl, None, None, None, bus.bits, elapsed, cfg.can.bitrate,
                      amplitude=traj.amplitude if isinstance(traj, Sinusoid) else None)
        s["mode"] = "realtime"
        s["realtime_measures"] = rt
        s["interrupted"] = bool(stop)
        s["preflight"] = rep.as_dict()
        if tel is not None:
            s["telemetry"] = {"published": tel.published, "dropped": tel.dropped, "robot": tel.robot}
        return s, ctrl
    finally:
        stack.close()
        for sig, h in old.items():
            signal.signal(sig, h)
        bus.shutdown()
        raw.shutdown()
