"""The zenoh options every telemetry-speaking command shares, applied over ``[telemetry]``."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from cableloop.config import TelemetrySection
from cableloop.errors import ConfigError

__all__ = ["add_zenoh_args", "apply_overrides", "check_zenoh_config"]


def add_zenoh_args(p: argparse.ArgumentParser, robot: bool = True) -> None:
    g = p.add_argument_group("telemetry (zenoh)")
    g.add_argument("--zenoh-listen", action="append", default=None, metavar="ENDPOINT",
                   help="listen on this zenoh endpoint, e.g. tcp/127.0.0.1:7447 (repeatable)")
    g.add_argument("--zenoh-connect", action="append", default=None, metavar="ENDPOINT",
                   help="connect to this zenoh endpoint: a router or a peer (repeatable)")
    g.add_argument("--zenoh-config", default=None, metavar="FILE.json5",
                   help="a zenoh config file: TLS certificates, user/password, access control (default: "
                        "[telemetry] zenoh_config); scripts/zenoh_certs.sh writes one per role")
    g.add_argument("--zenoh-mode", choices=("peer", "client"), default=None,
                   help="zenoh session mode (default: [telemetry] mode; client: through a router only)")
    if robot:
        g.add_argument("--robot", default=None, help="the <robot> part of the keys (default: [telemetry] robot)")


def apply_overrides(sec: TelemetrySection, args: argparse.Namespace, enable: bool = False) -> TelemetrySection:
    """[telemetry] with the command line applied; giving an endpoint turns telemetry on."""
    kw: dict[str, Any] = {}
    if getattr(args, "zenoh_listen", None):
        kw["listen"] = tuple(args.zenoh_listen)
    if getattr(args, "zenoh_connect", None):
        kw["connect"] = tuple(args.zenoh_connect)
    if getattr(args, "robot", None):
        kw["robot"] = args.robot
    if getattr(args, "zenoh_mode", None):
        kw["mode"] = args.zenoh_mode
    if getattr(args, "zenoh_config", None):
        kw["zenoh_config"] = args.zenoh_config
    if kw.get("listen") or kw.get("connect") or kw.get("zenoh_config") or enable:
        kw["enabled"] = True
    out = dataclasses.replace(sec, **kw)
    from cableloop.config import _endpoint, _robot_name

    for name, check in (("listen", _endpoint), ("connect", _endpoint)):
        msg = check(getattr(out, name))
        if msg:
            raise ConfigError(f"--zenoh-{name}: {msg}")
    check_zenoh_config(out.zenoh_config)
    msg = _robot_name(out.robot)
    if msg:
        raise ConfigError(f"--robot: {msg}, got {out.robot!r}")
    return out


def check_zenoh_config(path: str | None) -> None:
    """``--zenoh-config``: a file that exists (ConfigError, exit 2; zenoh parses it when the session opens)."""
    if path is not None and not Path(path).is_file():
        raise ConfigError(f"--zenoh-config: {path}: no such file")
