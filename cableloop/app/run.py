"""``cableloop run``: the controller in real time on a bus (hardware or a simulator process)."""

from __future__ import annotations

import contextlib
import gc
import logging
import signal
import time
from pathlib import Path
from typing import Any

from cableloop.app import compose
from cableloop.app.checks import check_bus_timing, checked_preflight
from cableloop.app.lockstep import fan_out_events
from cableloop.config import Config, TelemetrySection
from cableloop.controller import timing as rt_timing
from cableloop.controller.loop import Controller
from cableloop.controller.preflight import require_feasible
from cableloop.controller.session import RealtimeDriver, run_session
from cableloop.controller.summary import summarise
from cableloop.controller.timing import (
    FEEDBACK_WAIT,
    Pacer,
    apply_realtime,
    check_rt_config,
    hold_cpu_latency,
    normal_priority_wait,
)
from cableloop.controller.trajectory import Sinusoid, Trajectory
from cableloop.firmware_iface.bus import BusChoice, open_link
from cableloop.firmware_iface.canlog import TapBus

__all__ = ["run_realtime"]

log = logging.getLogger(__name__)


def run_realtime(cfg: Config | compose.Rig, traj: Trajectory, *, force: bool = False, interface: str | None = None,
                 channel: str | None = None, can_log: str | Path | None = None,
                 max_cycles: int | None = None, on_event=None,
                 telemetry: TelemetrySection | None = None, choice: BusChoice | None = None,
                 can_log_max_bytes: int = 0) -> tuple[dict[str, Any], Controller]:
    """Pre-flight, then run ``traj`` on the bus of ``[can]`` (or the override) at ``[control] rate``.

    SIGINT/SIGTERM run the plan down to a smooth stop, then disable; the GC is
    frozen and disabled during the loop (collected between phases)."""
    rig = cfg if isinstance(cfg, compose.Rig) else compose.build(cfg)
    cfg = rig.cfg
    rep = checked_preflight(rig.mech, cfg.control, traj)
    require_feasible(rep, force)
    bus_timing = check_bus_timing(cfg, rig.mech.n, choice, interface, channel)
    if bus_timing.warning:
        log.warning("bus timing: %s", bus_timing.warning)
    c = cfg.control
    T = rig.period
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
    # SYNCs timed by the bus's echoes of them: Controller._sync_interval
    link = open_link(cfg.can, interface, channel, own_echoes=True, choice=choice)
    raw = link.bus
    bus = TapBus(raw, can_log, max_bytes=can_log_max_bytes)
    stack = contextlib.ExitStack()
    latency = hold_cpu_latency(cfg.control.cpu_dma_latency)  # withdrawn when the run ends
    stack.callback(latency.release)
    rt.append(latency.message)
    for m in rt:
        log.info("real-time: %s", m)
    try:
        master = compose.master(rig, bus, link, time.perf_counter)
        tel = compose.open_telemetry(rig, telemetry, "controller", stack)
        ctrl = compose.controller(rig, master, traj, clock=time.perf_counter,
                                  on_event=fan_out_events(on_event, tel, time.perf_counter))
        if tel is not None:
            compose.observe(ctrl, tel)
        pacer = Pacer(T, c.timing, c.spin_window, phase=c.grid_phase, around_wait=around)
        driver = RealtimeDriver(pacer, feedback_wait=FEEDBACK_WAIT * T)
        gc.collect()
        gc.freeze()
        gc.disable()
        t0 = time.perf_counter()
        meter = rt_timing.RunQueueMeter()  # opened here: by the loop's own thread
        wait0 = meter.read()
        ctrl.run_queue = meter.read
        try:
            run_session(ctrl, driver, stop_requested=lambda: len(stop), max_cycles=max_cycles)
        finally:
            gc.enable()
            ctrl.run_queue = None
            wait1 = meter.read()
            meter.close()
        elapsed = time.perf_counter() - t0
        s = summarise(ctrl.outcome(), None, None, None, bus.bits, elapsed, cfg.can.bitrate,
                      amplitude=traj.amplitude if isinstance(traj, Sinusoid) else None)
        s["mode"] = "realtime"
        s["realtime_measures"] = rt
        s["bus_timing"] = bus_timing.to_json()
        # the SYNC to the cycle's last FB read, over the cycles whose feedback all came
        s["feedback_us"] = {**rt_timing.percentiles_us(driver.feedback_times), "cycles": len(driver.feedback_times),
                            "wait": driver.feedback_wait * 1e6}
        # the loop's time runnable without a CPU: a busy host's share of any deadline misses
        s["run_queue_wait_s"] = None if wait0 is None or wait1 is None else wait1 - wait0
        # what the deadline misses lost (Σ period - T) and how much of it the loop waited for a CPU
        s["deadline_miss_excess_s"] = ctrl.stats.miss_excess
        s["deadline_miss_wait_s"] = ctrl.stats.miss_wait
        s["command_gap_max_s"] = master.command_gap_max
        s["interrupted"] = bool(stop)
        s["preflight"] = rep.as_dict()
        s["bus"] = {"channel_info": str(getattr(raw, "channel_info", "")), "fd": link.fd}
        if can_log is not None:
            s["can_log"] = bus.log_summary(can_log)
        if tel is not None:
            tel.summary(s, time.perf_counter())
            tel.close()  # the queue drained and no query answered after the counts are read
            s["telemetry"] = {"published": tel.published, "dropped": tel.dropped, "robot": tel.robot,
                              "queries_answered": tel.queries_answered}
        return s, ctrl
    finally:
        stack.close()
        for sig, h in old.items():
            signal.signal(sig, h)
        bus.shutdown()
        raw.shutdown()
