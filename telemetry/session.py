"""zenoh sessions from ``[telemetry]`` (+ the command-line overrides), always explicit.

Multicast scouting is off unless ``multicast_scouting = true``: peers find each
other through the listed endpoints (and a router, if any), so nothing is sent
to a multicast group by default.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

from cableloop.config import TelemetrySection
from cableloop.errors import ConfigError

__all__ = ["zenoh_config", "open_session", "add_zenoh_args", "apply_overrides"]


def zenoh_config(sec: TelemetrySection, mode: str | None = None):
    import zenoh

    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode or sec.mode))
    c.insert_json5("scouting/multicast/enabled", json.dumps(bool(sec.multicast_scouting)))
    c.insert_json5("listen/endpoints", json.dumps(list(sec.listen)))
    c.insert_json5("connect/endpoints", json.dumps(list(sec.connect)))
    return c


def open_session(sec: TelemetrySection, mode: str | None = None):
    """An open zenoh session (use as a context manager); ConfigError (exit 2) if zenoh refuses."""
    try:
        import zenoh
    except ImportError:
        raise ConfigError("telemetry: eclipse-zenoh is not installed (pip install 'cableloop[telemetry]')") from None
    try:
        return zenoh.open(zenoh_config(sec, mode))
    except Exception as e:  # zenoh.ZError: bad endpoint, port in use, no router reachable in client mode
        raise ConfigError(f"telemetry: cannot open a zenoh session (mode {mode or sec.mode}, listen "
                          f"{list(sec.listen)}, connect {list(sec.connect)}): {e}") from None


def add_zenoh_args(p: argparse.ArgumentParser, robot: bool = True) -> None:
    g = p.add_argument_group("telemetry (zenoh)")
    g.add_argument("--zenoh-listen", action="append", default=None, metavar="ENDPOINT",
                   help="listen on this zenoh endpoint, e.g. tcp/127.0.0.1:7447 (repeatable)")
    g.add_argument("--zenoh-connect", action="append", default=None, metavar="ENDPOINT",
                   help="connect to this zenoh endpoint: a router or a peer (repeatable)")
    g.add_argument("--zenoh-mode", choices=("peer", "client"), default=None,
                   help="zenoh session mode (default: [telemetry] mode; client: through a router only)")
    if robot:
        g.add_argument("--robot", default=None, help="the <robot> part of the keys (default: [telemetry] robot)")


def apply_overrides(sec: TelemetrySection, args: argparse.Namespace, enable: bool = False) -> TelemetrySection:
    """[telemetry] with the command line applied; giving an endpoint turns telemetry on."""
    kw = {}
    if getattr(args, "zenoh_listen", None):
        kw["listen"] = tuple(args.zenoh_listen)
    if getattr(args, "zenoh_connect", None):
        kw["connect"] = tuple(args.zenoh_connect)
    if getattr(args, "robot", None):
        kw["robot"] = args.robot
    if getattr(args, "zenoh_mode", None):
        kw["mode"] = args.zenoh_mode
    if kw.get("listen") or kw.get("connect") or enable:
        kw["enabled"] = True
    out = dataclasses.replace(sec, **kw)
    from cableloop.config import _endpoint, _robot_name

    for name, check in (("listen", _endpoint), ("connect", _endpoint)):
        msg = check(getattr(out, name))
        if msg:
            raise ConfigError(f"--zenoh-{name}: {msg}")
    msg = _robot_name(out.robot)
    if msg:
        raise ConfigError(f"--robot: {msg}, got {out.robot!r}")
    return out
