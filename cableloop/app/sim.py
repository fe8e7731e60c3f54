"""``cableloop sim``: the HIL simulator as its own process on any python-can bus."""

from __future__ import annotations

import argparse
import contextlib
import signal

from cableloop.app import compose
from cableloop.hil_sim.faults import FAULT_HELP
from cableloop.jsonio import emit

__all__ = ["configure"]


def configure(p: argparse.ArgumentParser) -> None:
    """``cableloop sim``."""
    p.add_argument("config")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                   help="lockstep: one control period of physics per CMD (deterministic; for a controller "
                        "that keeps time by its CMDs); realtime: physics follows the wall clock (use it "
                        "with `cableloop run`, whose EKF integrates the measured period)")
    p.add_argument("--duration", type=float, default=None, help="s of wall clock (default: until SIGTERM)")
    p.add_argument("--fault", action="append", default=[], metavar="NAME[:KEY=VALUE,...]", help=FAULT_HELP)
    p.add_argument("--plant", metavar="TRUTH.toml", default=None,
                   help="simulate hardware that differs from the config: a TOML whose [mechanism], [spring] "
                        "and [sim] keys override the config's for the plant only")
    p.add_argument("--node-impl", choices=("python", "c"), default=None,
                   help="the virtual nodes' protocol logic (default: [sim] node_impl): python, or c, the "
                        "firmware's own firmware_iface/c/cl_node.c, built with the C compiler on first use")
    p.add_argument("--json", action="store_true", help="print a summary object at exit")
    from cableloop.app.bus_args import add_bus_args
    from cableloop.app.zenoh_args import add_zenoh_args

    add_bus_args(p)
    add_zenoh_args(p)
    p.set_defaults(func=_sim)


def _sim(args: argparse.Namespace) -> int:
    from cableloop.app.bus_args import bus_choice
    from cableloop.firmware_iface.bus import open_link
    from cableloop.hil_sim.faults import parse_faults

    rig = compose.with_node_impl(compose.load(args.config, args.plant), args.node_impl)
    cfg = rig.cfg
    parse_faults(args.fault)  # validated before anything opens
    choice = bus_choice(args)
    stopping = []
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(1))
    from cableloop.app.zenoh_args import apply_overrides

    tsec = apply_overrides(cfg.telemetry, args)
    with contextlib.ExitStack() as stack:
        tel = None
        if tsec.enabled:
            tel = stack.enter_context(compose.telemetry(rig, tsec, role="sim", rate=tsec.state_rate))
        link = open_link(cfg.can, choice=choice)
        bus = stack.enter_context(link.bus)
        sim = compose.simulator(rig, bus, mode=args.mode, fd=link.fd, extra_faults=tuple(args.fault),
                                on_truth=None if tel is None else tel.truth_tap,
                                truth_period=1.0 / tsec.state_rate)
        from cableloop.controller.timing import percentiles_us, run_queue_wait

        wait0 = run_queue_wait()
        try:
            sim.run(args.duration, stop=lambda: bool(stopping))
        except KeyboardInterrupt:
            pass
        wait1 = run_queue_wait()
    tr = sim.truth()
    s = sim.stats
    out = {"sim_time": tr.t, "cmds": s.cmds, "frames_in": s.frames_in, "frames_out": s.frames_out,
           "dropped": s.dropped, "corrupted": s.corrupted, "delayed": s.delayed, "slack_events": tr.slack_events,
           "node_states": {n.node: n.state.name for n in sim.nodes},
           "node_faults": {n.node: n.fault.name for n in sim.nodes}, "node_impl": sim.node_impl,
           "p": tr.p.tolist(),
           "run_queue_wait_s": None if wait0 is None or wait1 is None else wait1 - wait0,
           "answer_latency_us": percentiles_us(list(s.answer_latency)),
           "bus": {"interface": link.interface, "channel": link.channel, "fd": link.fd}}
    emit(out, args.json, f"simulated {tr.t:.3f} s, {s.cmds} commands, nodes "
         + ", ".join(f"{n.node}:{n.state.name}/{n.fault.name}" for n in sim.nodes))
    return 0
