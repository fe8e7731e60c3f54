"""``cableloop can``: bus load, live monitor, log decode/replay, C codec generation."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from cableloop.app.bus_args import add_bus_args, bus_choice
from cableloop.app.compose import load
from cableloop.firmware_iface.busload import cyclic_load
from cableloop.firmware_iface.codec import DBC_PATH, FrameError
from cableloop.firmware_iface.frames import parse
from cableloop.jsonio import emit

__all__ = ["configure", "C_DIR", "generate_c"]

C_DIR = DBC_PATH.with_name("c")


def configure(p: argparse.ArgumentParser) -> None:
    """``cableloop can busload | monitor | decode | replay | gen-c``."""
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
    r.add_argument("--json", action="store_true")
    r.set_defaults(func=_replay)

    g = csub.add_parser("gen-c", help="regenerate firmware_iface/c/ from the DBC (cantools)")
    g.add_argument("--out", default=str(C_DIR))
    g.add_argument("--json", action="store_true")
    g.set_defaults(func=_gen_c)


def _busload(args: argparse.Namespace) -> int:
    rig = load(args.config)
    cfg, n = rig.cfg, rig.mech.n
    rate = args.rate or cfg.control.rate
    bl = cyclic_load(n, rate, cfg.can.bitrate, cfg.can.status_period, cfg.can.fd, cfg.can.data_bitrate)
    out = {"bus_load": bl.load, "bits_per_second": bl.bits_per_second, "frames_per_second": bl.frames_per_second,
           "breakdown": bl.breakdown, "nodes": n, "rate_hz": rate, "bitrate": cfg.can.bitrate, "fd": cfg.can.fd}
    text = (f"{n} nodes at {rate:g} Hz on {cfg.can.bitrate / 1e6:g} Mbit/s{' FD' if cfg.can.fd else ''}: "
            f"bus load {100 * bl.load:.1f} % (worst-case stuffing), {bl.frames_per_second:.0f} frames/s\n"
            + "\n".join(f"  {k:7} {100 * v:5.1f} %" for k, v in bl.breakdown.items()))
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
    end = None if args.duration is None else time.monotonic() + args.duration
    with open_bus(cfg.can, choice=bus_choice(args)) as bus:
        while end is None or time.monotonic() < end:
            msg = bus.recv(timeout=0.1)
            if msg is not None:
                _print(_describe(msg), args.json)
    return 0


def _decode(args: argparse.Namespace) -> int:
    from cableloop.firmware_iface.canlog import read_log

    for msg in read_log(args.log):
        _print(_describe(msg), args.json)
    return 0


def _replay(args: argparse.Namespace) -> int:
    import can

    from cableloop.firmware_iface.bus import open_bus

    cfg = load(args.config).cfg
    n = 0
    with open_bus(cfg.can, choice=bus_choice(args)) as bus:
        for msg in can.MessageSync(can.LogReader(args.log)):
            bus.send(msg)
            n += 1
    emit({"frames": n}, args.json, f"replayed {n} frames")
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
