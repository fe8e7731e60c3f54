"""``cableloop can``: bus load, live monitor, log decode/replay, C codec generation."""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from cableloop.app.bus_args import add_bus_args, bus_choice
from cableloop.app.compose import load
from cableloop.controller.timing import FEEDBACK_WAIT
from cableloop.errors import ConfigError
from cableloop.firmware_iface.busload import cycle_window, cyclic_load
from cableloop.firmware_iface.codec import DBC_PATH, FrameError
from cableloop.firmware_iface.frames import CTRL_CLEAR_FAULT, CTRL_ENABLE, Command, NodeCtrl, parse
from cableloop.firmware_iface.states import Mode
from cableloop.jsonio import emit

if TYPE_CHECKING:
    import can

    from cableloop.firmware_iface.master import NodeView

__all__ = ["configure", "C_DIR", "generate_c"]

C_DIR = DBC_PATH.with_name("c")


def configure(p: argparse.ArgumentParser) -> None:
    """``cableloop can busload | monitor | decode | replay | nodes | gen-c``."""
    csub = p.add_subparsers(dest="can_command", required=True, metavar="ACTION")

    b = csub.add_parser("busload", help="bus load of the cyclic traffic (worst-case stuffing)")
    b.add_argument("config")
    b.add_argument("--rate", type=float, default=None, help="control rate in Hz (default: [control] rate)")
    b.add_argument("--json", action="store_true")
    b.set_defaults(func=_busload)

    m = csub.add_parser("monitor", help="decode live traffic on the configured bus")
    m.add_argument("config")
    add_bus_args(m)
    m.add_argument("--duration", type=float, default=None, help="s (default: until Ctrl-C)")
    m.add_argument("--json", action="store_true", help="one JSON object per frame")
    m.set_defaults(func=_monitor)

    d = csub.add_parser("decode", help="decode a CAN log file (candump .log, .blf, .asc)")
    d.add_argument("log")
    d.add_argument("--json", action="store_true")
    d.set_defaults(func=_decode)

    r = csub.add_parser("replay", help="replay a CAN log onto the configured bus")
    r.add_argument("config")
    r.add_argument("log")
    add_bus_args(r)
    r.add_argument("--live", action="store_true",
                   help="allow a bus other than the in-process virtual one (it may reach powered nodes)")
    r.add_argument("--all-frames", action="store_true",
                   help="also send NODE_CTRL enable and CMD frames with FORCE modes (stripped by default: "
                        "replayed open loop they would move a powered rig)")
    r.add_argument("--json", action="store_true")
    r.set_defaults(func=_replay)

    nd = csub.add_parser("nodes", help="the nodes' states and faults from their STATUS frames; --clear "
                                        "sends NODE_CTRL clear_fault to the nodes in FAULT (to READY)")
    nd.add_argument("config")
    add_bus_args(nd)
    nd.add_argument("--wait", type=float, default=None,
                    help="s to listen for STATUS frames (default: twice [can] heartbeat_timeout)")
    nd.add_argument("--clear", action="store_true",
                    help="confirm: clear the faults (the nodes go to READY; nothing moves until a new `run` "
                         "enables them). Find and remove the cause first")
    nd.add_argument("--json", action="store_true")
    nd.set_defaults(func=_nodes)

    g = csub.add_parser("gen-c", help="regenerate firmware_iface/c/ from the DBC (cantools)")
    g.add_argument("--out", default=str(C_DIR))
    g.add_argument("--json", action="store_true")
    g.set_defaults(func=_gen_c)


def _busload(args: argparse.Namespace) -> int:
    rig = load(args.config)
    cfg, n = rig.cfg, rig.mech.n
    if args.rate is not None and not (math.isfinite(args.rate) and 0 < args.rate <= 100_000):
        raise ConfigError(f"--rate: expected a control rate in (0, 100000] Hz, got {args.rate:g}")
    rate = args.rate or cfg.control.rate
    bl = cyclic_load(n, rate, cfg.can.bitrate, cfg.can.status_period, cfg.can.fd, cfg.can.data_bitrate)
    w = cycle_window(n, cfg.can.bitrate, cfg.can.fd, cfg.can.data_bitrate)
    wait = FEEDBACK_WAIT / rate
    out = {"bus_load": bl.load, "bits_per_second": bl.bits_per_second, "frames_per_second": bl.frames_per_second,
           "breakdown": bl.breakdown, "nodes": n, "rate_hz": rate, "bitrate": cfg.can.bitrate, "fd": cfg.can.fd,
           "cycle_least_us": w.least * 1e6, "cycle_most_us": w.most * 1e6, "feedback_wait_us": wait * 1e6}
    text = (f"{n} nodes at {rate:g} Hz on {cfg.can.bitrate / 1e6:g} Mbit/s{' FD' if cfg.can.fd else ''}: "
            f"bus load {100 * bl.load:.1f} % (worst-case stuffing), {bl.frames_per_second:.0f} frames/s\n"
            + "\n".join(f"  {k:7} {100 * v:5.1f} %" for k, v in bl.breakdown.items())
            + f"\none cycle's CMD and FB frames: {w.least * 1e6:.0f}-{w.most * 1e6:.0f} µs (no stuffing - worst "
              f"case behind a STATUS frame) of the {wait * 1e6:.0f} µs feedback wait")
    emit(out, args.json, text)
    return 0


def _describe(msg) -> dict:
    d = {"t": msg.timestamp, "id": f"0x{msg.arbitration_id:03X}", "data": msg.data.hex()}
    try:
        f = parse(msg)
        d["frame"] = type(f).__name__
        d.update({k: (v.name if hasattr(v, "name") else [getattr(x, "name", x) for x in v] if isinstance(v, tuple)
                      else v) for k, v in vars(f).items()})
    except FrameError as e:
        d["reject"] = e.reason
        d["detail"] = str(e)
    return d


def _print(d: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(d), flush=True)
    else:
        rest = {k: v for k, v in d.items() if k not in ("t", "id", "data")}
        print(f"{d['t']:.6f} {d['id']} {d['data']:<16} {rest}", flush=True)


def _monitor(args: argparse.Namespace) -> int:
    from cableloop.firmware_iface.bus import open_bus

    cfg = load(args.config).cfg
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError(f"--duration: expected a positive number of seconds, got {args.duration:g}")
    end = None if args.duration is None else time.monotonic() + args.duration
    with open_bus(cfg.can, choice=bus_choice(args)) as bus:
        while end is None or time.monotonic() < end:
            msg = bus.recv(timeout=0.1)
            if msg is not None:
                _print(_describe(msg), args.json)
    return 0


def _left_fault(view: NodeView) -> Callable[[], bool]:
    from cableloop.firmware_iface.states import State

    return lambda: view.state is not State.FAULT


def _nodes(args: argparse.Namespace) -> int:
    """States and faults of the config's nodes; with ``--clear`` the documented way back from
    FAULT (NODE_CTRL clear_fault, retried within ``enable_timeout``). Exit 4 if a node is
    silent or stays in FAULT."""
    from cableloop.errors import EXIT_NODES
    from cableloop.firmware_iface.bus import open_link
    from cableloop.firmware_iface.master import BusMaster
    from cableloop.firmware_iface.states import State

    rig = load(args.config)
    cfg = rig.cfg
    wait = 2 * cfg.can.heartbeat_timeout if args.wait is None else args.wait
    if not (math.isfinite(wait) and 0 < wait <= 60):
        raise ConfigError(f"--wait: expected a positive number of seconds up to 60, got {wait:g}")
    link = open_link(cfg.can, choice=bus_choice(args))
    with link.bus as bus:
        m = BusMaster(bus, list(rig.node_ids), cfg.can.heartbeat_timeout, fd=link.fd)

        def heard() -> bool:
            return all(v.last_status is not None for v in m.nodes.values())

        try:
            m.wait_for(heard, wait, "STATUS")
        except TimeoutError:
            pass
        before = {i: (v.state.name, v.fault.name) for i, v in m.nodes.items() if v.last_status is not None}
        cleared: dict[int, int] = {}
        if args.clear:
            for i, v in m.nodes.items():
                if v.last_status is not None and v.state is State.FAULT:
                    cleared[i] = m.ctrl_until(CTRL_CLEAR_FAULT, i, _left_fault(v), cfg.control.enable_timeout)
        now = m.clock()
        nodes = {str(i): {"state": v.state.name if v.last_status is not None else None,
                          "fault": v.fault.name if v.last_status is not None else None,
                          "status_age": None if v.last_status is None else now - v.last_status,
                          "rejects": v.node_rejects} for i, v in m.nodes.items()}
    silent = [i for i, v in nodes.items() if v["state"] is None]
    faulted = [i for i, v in nodes.items() if v["state"] == "FAULT"]
    out = {"nodes": nodes, "silent": silent, "cleared": sorted(str(i) for i in cleared if str(i) not in faulted),
           "bus": {"interface": link.interface, "channel": link.channel}}
    lines = [f"node {i}: " + (f"no STATUS within {wait:.2f} s" if v["state"] is None else
                              f"{v['state']}" + (f"/{v['fault']}" if v["fault"] != "NONE" else "")
                              + (f" (was {'/'.join(before[int(i)])}, cleared)" if int(i) in cleared
                                 and v["state"] != "FAULT" else ""))
             for i, v in nodes.items()]
    if faulted and not args.clear:
        lines.append("nodes in FAULT: remove the cause, then `cableloop can nodes CONFIG --clear`; "
                     "motion needs a new `cableloop run`")
    emit(out, args.json, "\n".join(lines))
    return EXIT_NODES if silent or (args.clear and faulted) else 0


def _decode(args: argparse.Namespace) -> int:
    for msg in _log_frames(args.log):
        _print(_describe(msg), args.json)
    return 0


def _log_frames(path: str) -> Iterator[can.Message]:
    """The frames of a CAN log, one by one; ConfigError (exit 2) naming the file if it is none."""
    import can

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{path}: no such CAN log file")
    try:
        reader = can.LogReader(str(p))
    except (OSError, ValueError, NotImplementedError) as e:
        raise ConfigError(f"{path}: not a CAN log python-can reads (.log, .asc, .blf, .trc, .csv): {e}") from None
    try:
        yield from reader
    except (OSError, ValueError, UnicodeDecodeError, IndexError, KeyError) as e:
        raise ConfigError(f"{path}: not a CAN log python-can reads: {type(e).__name__}: {e}") from None


def _moves_hardware(msg: can.Message) -> bool:
    """A NODE_CTRL enable, or a CMD with a node in FORCE mode."""
    try:
        f = parse(msg)
    except FrameError:
        return False
    if isinstance(f, NodeCtrl):
        return f.command == CTRL_ENABLE
    return isinstance(f, Command) and any(m == Mode.FORCE for m in f.modes)


def _replay(args: argparse.Namespace) -> int:
    import can

    from cableloop.firmware_iface.bus import open_bus, resolve_bus

    cfg = load(args.config).cfg
    choice = bus_choice(args)
    iface = resolve_bus(cfg.can, choice=choice).interface
    if iface != "virtual" and not args.live:
        raise ConfigError(f"--live: replaying onto a {iface} bus may reach powered nodes; say --live to do it "
                          "(enable and force frames are stripped unless --all-frames)")
    frames = list(_log_frames(args.log))  # read (and checked) whole before anything is sent
    n = stripped = 0
    with open_bus(cfg.can, choice=choice) as bus:
        for msg in can.MessageSync(frames):
            if not args.all_frames and _moves_hardware(msg):
                stripped += 1
                continue
            bus.send(msg)
            n += 1
    emit({"frames": n, "stripped": stripped}, args.json,
         f"replayed {n} frames" + (f", {stripped} enable/force frames stripped" if stripped else ""))
    return 0


def generate_c(out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    subprocess.run([sys.executable, "-m", "cantools", "generate_c_source", str(DBC_PATH), "-o", str(out),
                    "--database-name", "cableloop_can", "--use-round"], check=True, capture_output=True)
    return sorted(out.glob("cableloop_can.*"))


def _gen_c(args: argparse.Namespace) -> int:
    files = generate_c(Path(args.out))
    emit({"files": [str(f) for f in files]}, args.json, "\n".join(str(f) for f in files))
    return 0
