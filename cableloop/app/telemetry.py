"""``cableloop echo | record | replay | router | dash``: the telemetry tools."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
import time
from pathlib import Path

from cableloop.app.compose import load
from cableloop.app.zenoh_args import add_zenoh_args
from cableloop.config import TelemetrySection
from cableloop.errors import ConfigError
from cableloop.jsonio import emit

__all__ = ["configure_echo", "configure_record", "configure_replay", "configure_router", "configure_dash",
           "configure_foxglove"]

log = logging.getLogger(__name__)


def _section(args: argparse.Namespace) -> TelemetrySection:
    from cableloop.app.zenoh_args import apply_overrides

    base = load(args.config).cfg.telemetry if getattr(args, "config", None) else TelemetrySection()
    sec = apply_overrides(base, args, enable=True)
    if not (sec.listen or sec.connect or sec.zenoh_config or sec.multicast_scouting):
        log.warning("no zenoh endpoint: this session listens nowhere and connects to nothing, so no robot can "
                    "reach it. One machine: --zenoh-listen tcp/127.0.0.1:7447 here and --zenoh-connect "
                    "tcp/127.0.0.1:7447 on the robot; a lab: --zenoh-connect to the router (docs/telemetry.md)")
    return sec


def _until_signal(duration: float | None) -> threading.Event:
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    if duration is not None:
        timer = threading.Timer(duration, stop.set)
        timer.daemon = True  # never keeps the process alive after a signal
        timer.start()
    return stop


def configure_echo(e: argparse.ArgumentParser) -> None:
    """``cableloop echo``."""
    e.add_argument("keyexpr", nargs="?", default="cableloop/**", help="zenoh key expression (default cableloop/**)")
    e.add_argument("--config", default=None, help="take [telemetry] endpoints from this config")
    e.add_argument("--duration", type=float, default=None, help="s, then exit (default: until Ctrl-C)")
    e.add_argument("--count", type=int, default=None, help="exit after this many samples")
    e.add_argument("--json", action="store_true", help="one JSON object per line: {key, msg}")
    add_zenoh_args(e, robot=False)
    e.set_defaults(func=_echo)



def configure_record(r: argparse.ArgumentParser) -> None:
    """``cableloop record``."""
    r.add_argument("out", help="output file: .mcap (MCAP, a JSON-schema channel per key; Foxglove and PlotJuggler "
                               "open it) or .jsonl (one {rx, key, payload} per line)")
    r.add_argument("--keyexpr", default="cableloop/**")
    r.add_argument("--config", default=None)
    r.add_argument("--duration", type=float, default=None)
    r.add_argument("--json", action="store_true", help="print a summary object at exit")
    add_zenoh_args(r, robot=False)
    r.set_defaults(func=_record)



def configure_replay(p: argparse.ArgumentParser) -> None:
    """``cableloop replay``."""
    p.add_argument("recording", help="a file written by `cableloop record` (.jsonl or .mcap)")
    p.add_argument("--speed", type=float, default=1.0, help="time scale (2 = twice as fast)")
    p.add_argument("--robot", default=None, help="publish under this robot name instead")
    p.add_argument("--json", action="store_true", help="print a summary object at exit")
    add_zenoh_args(p, robot=False)
    p.set_defaults(func=_replay)



def configure_router(ro: argparse.ArgumentParser) -> None:
    """``cableloop router``."""
    ro.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                    help="endpoint(s) to listen on (default tcp/127.0.0.1:7447, or the --zenoh-config file's); "
                         "for a lab network use TLS with access control: --zenoh-config (docs/telemetry.md)")
    ro.add_argument("--zenoh-config", default=None, metavar="FILE.json5",
                    help="a zenoh config file: TLS listener, client certificates, access control "
                         "(scripts/zenoh_certs.sh writes router.json5)")
    ro.add_argument("--duration", type=float, default=None)
    ro.add_argument("--json", action="store_true", help="print a summary object at exit")
    ro.set_defaults(func=_router)



def configure_dash(d: argparse.ArgumentParser) -> None:
    """``cableloop dash``."""
    d.add_argument("--port", type=int, default=8050)
    d.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1: this machine only)")
    d.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                   help="a host name the page may be opened by besides this machine's own names and IP addresses "
                        "(requests naming any other Host or Origin are refused: DNS rebinding); repeatable")
    d.add_argument("--config", default=None)
    d.add_argument("--duration", type=float, default=None)
    d.add_argument("--json", action="store_true", help="print a summary object at exit")
    add_zenoh_args(d, robot=False)
    d.set_defaults(func=_dash)


def configure_foxglove(f: argparse.ArgumentParser) -> None:
    """``cableloop foxglove``."""
    f.add_argument("--port", type=int, default=8765, help="WebSocket port (default 8765, Foxglove's; 0: any free)")
    f.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1: this machine only)")
    f.add_argument("--config", default=None, help="take [telemetry] endpoints from this config")
    f.add_argument("--duration", type=float, default=None, help="s, then exit (default: until Ctrl-C)")
    f.add_argument("--json", action="store_true", help="print a summary object at exit")
    add_zenoh_args(f, robot=False)
    f.set_defaults(func=_foxglove)


def _echo(args: argparse.Namespace) -> int:
    from cableloop.telemetry.schema import decode
    from cableloop.telemetry.session import open_session

    sec = _section(args)
    stop = _until_signal(args.duration)
    n = [0]

    def on(sample) -> None:
        k = str(sample.key_expr)
        try:
            msg = decode(sample.payload.to_bytes())
        except ValueError as e:
            print(f"{k}: (not decoded: {e})", file=sys.stderr)
            return
        print(json.dumps({"key": k, "msg": msg}) if args.json else f"{k} t={msg['t']:.4f} "
              + " ".join(f"{a}={b}" for a, b in msg.items() if a not in ("v", "t", "wall", "robot")), flush=True)
        n[0] += 1
        if args.count is not None and n[0] >= args.count:
            stop.set()

    with open_session(sec) as s:
        sub = s.declare_subscriber(args.keyexpr, on)
        stop.wait()
        sub.undeclare()
    return 0


def _record(args: argparse.Namespace) -> int:
    from cableloop.telemetry.recording import open_writer
    from cableloop.telemetry.session import open_session

    sec = _section(args)
    out = open_writer(args.out)  # exit 2 before any session if it cannot be written
    stop = _until_signal(args.duration)
    n = [0]
    dropped = [0]
    failure: list[str] = []
    lock = threading.Lock()

    def on(sample) -> None:
        k, payload = str(sample.key_expr), sample.payload.to_bytes()
        with lock:
            if failure:
                dropped[0] += 1
                return
            try:
                out.write(k, payload)
                n[0] += 1
            except OSError as e:  # disk full or gone: stop writing, say so, keep the session
                failure.append(f"{args.out}: {e.strerror or e}")
                dropped[0] += 1
                log.warning("recording stopped: %s (the robots are not affected)", failure[0])

    try:
        with open_session(sec) as s:
            sub = s.declare_subscriber(args.keyexpr, on)
            stop.wait()
            sub.undeclare()
    finally:
        with lock:
            try:
                out.close()
            except OSError as e:
                failure.append(f"{args.out}: {e.strerror or e}")
    err = failure[0] if failure else None
    emit({"recorded": n[0], "file": args.out, "format": "mcap" if Path(args.out).suffix.lower() == ".mcap" else "jsonl",
          "dropped": dropped[0], "error": err}, args.json,
         f"recorded {n[0]} samples to {args.out}" + (f"; stopped: {err}, {dropped[0]} samples not written" if err
                                                      else ""))
    return 0


def _replay(args: argparse.Namespace) -> int:
    import zenoh

    from cableloop.telemetry.recording import read_recording
    from cableloop.telemetry.session import open_session

    if not args.speed > 0:
        raise ConfigError(f"--speed: expected a positive factor, got {args.speed}")
    rows = list(read_recording(args.recording))
    sec = _section(args)
    stop = _until_signal(None)
    with open_session(sec) as s:
        time.sleep(0.5)  # let subscribers connect
        t0, w0 = (rows[0].rx if rows else 0.0), time.time()
        for row in rows:
            if stop.is_set():
                break
            delay = (row.rx - t0) / args.speed - (time.time() - w0)
            if delay > 0:
                time.sleep(delay)
            k, payload = row.key, row.payload
            if args.robot:
                parts = k.split("/")
                if len(parts) > 2:
                    parts[1] = args.robot
                    k = "/".join(parts)
                    try:
                        m = json.loads(payload)
                        m["robot"] = args.robot
                        payload = json.dumps(m).encode()
                    except (ValueError, TypeError):  # not a cableloop message: replayed as recorded
                        pass
            s.put(k, payload, encoding=zenoh.Encoding.APPLICATION_JSON)
    emit({"replayed": len(rows)}, args.json, f"replayed {len(rows)} samples")
    return 0


def _router(args: argparse.Namespace) -> int:
    from cableloop.app.zenoh_args import check_zenoh_config
    from cableloop.telemetry.session import open_session

    check_zenoh_config(args.zenoh_config)
    default = [] if args.zenoh_config else ["tcp/127.0.0.1:7447"]
    sec = TelemetrySection(enabled=True, listen=tuple(args.listen or default), zenoh_config=args.zenoh_config)
    stop = _until_signal(args.duration)
    with open_session(sec, mode="router") as s:
        exposed = [e for e in sec.listen if e.startswith("tcp/") and not e.startswith(("tcp/127.", "tcp/[::1]"))]
        if exposed and not args.zenoh_config:
            log.warning("listening on %s without TLS or access control: anyone who reaches it can read and "
                        "spoof every robot's telemetry (docs/telemetry.md, Lab network)", ", ".join(exposed))
        where = ", ".join(sec.listen) or f"the endpoints of {args.zenoh_config}"
        print(f"zenoh router {s.zid()} listening on {where}", file=sys.stderr, flush=True)
        stop.wait()
    emit({"listen": list(sec.listen), "zenoh_config": args.zenoh_config}, args.json, "router stopped")
    return 0


def _dash(args: argparse.Namespace) -> int:
    from cableloop.telemetry.dash import serve

    sec = _section(args)
    stop = _until_signal(args.duration)
    stats = serve(sec, args.host, args.port, stop, tuple(args.allow_host))
    emit(stats, args.json, f"dashboard served {stats['samples']} samples to {stats['clients']} client(s)")
    return 0


def _foxglove(args: argparse.Namespace) -> int:
    from cableloop.telemetry.foxglove_bridge import need_foxglove, serve

    need_foxglove()
    if not 0 <= args.port <= 65535:
        raise ConfigError(f"--port: expected 0..65535, got {args.port}")
    sec = _section(args)
    stop = _until_signal(args.duration)
    stats = serve(sec, args.host, args.port, stop)
    emit(stats, args.json, f"foxglove bridge forwarded {stats['forwarded']} samples of {len(stats['robots'])} "
                           f"robot(s)")
    return 0
