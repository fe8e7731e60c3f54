"""What the dashboard accepts: from the zenoh network (robot names, payloads) and from
browsers (the Host and Origin of a request).

Anyone who reaches the zenoh network can publish under ``cableloop/**``; every string from
there is data, never markup (the page renders it as text), and is bounded here before it
reaches a browser: a key-safe robot name, JSON without NaN/∞ (which browsers' ``JSON.parse``
refuses, ending the whole batch), no nesting deeper than ``MAX_DEPTH``, no string longer than
``MAX_STRING``, no payload larger than ``MAX_PAYLOAD``. The Host check stops DNS rebinding (a
hostile page whose name resolves to this machine reading the stream); the Origin check stops
other sites' pages from reading it.
"""

from __future__ import annotations

import ipaddress
import json
import math
import re
import socket
from collections.abc import Iterable
from typing import Any

from cableloop.telemetry.schema import decode

__all__ = ["robot_name", "clean", "decode_untrusted", "HostCheck", "MAX_PAYLOAD", "MAX_STRING", "MAX_DEPTH",
           "MAX_ITEMS"]

ROBOT = re.compile(r"[A-Za-z0-9_.-]{1,64}")
"""a robot name as ``[telemetry] robot`` allows it (letters, digits, ``- _ .``), at most 64 long"""
MAX_PAYLOAD = 256 * 1024
"""bytes: a larger sample is dropped unread (the largest honest one, ``config``, is ~4 KB)"""
MAX_STRING = 512
"""characters kept of a string (longer ones are cut and marked …)"""
MAX_DEPTH = 8
"""nesting levels kept (deeper values become null)"""
MAX_ITEMS = 256
"""entries kept of a list or object"""


def robot_name(key: str) -> str | None:
    """The ``<robot>`` of ``cableloop/<robot>/…``, or None if it is not a key-safe name."""
    parts = key.split("/")
    if len(parts) < 3 or not ROBOT.fullmatch(parts[1]):
        return None
    return parts[1]


def clean(v: Any, depth: int = 0) -> Any:
    """``v`` as plain JSON a browser parses: non-finite numbers null, long strings cut, deep or
    wide structures bounded."""
    if isinstance(v, bool) or v is None or isinstance(v, int):
        return v
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, str):
        return v if len(v) <= MAX_STRING else v[:MAX_STRING] + "…"
    if depth >= MAX_DEPTH:
        return None
    if isinstance(v, dict):
        return {clean(str(k)): clean(x, depth + 1) for k, x in list(v.items())[:MAX_ITEMS]}
    if isinstance(v, (list, tuple)):
        return [clean(x, depth + 1) for x in list(v)[:MAX_ITEMS]]
    return None


def decode_untrusted(payload: bytes) -> dict[str, Any]:
    """A sample from the network as a cleaned message; ValueError for anything that is not one
    (too large, not UTF-8 JSON, nested past the parser's recursion, not a v1 message)."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes")
    try:
        msg = decode(payload)
    except RecursionError:
        raise ValueError("nested too deeply") from None
    out = clean(msg)
    json.dumps(out, allow_nan=False)  # what the page will parse
    return out


class HostCheck:
    """The Host (and Origin, when a browser sends one) a request may carry: this machine's
    loopback names, the bound address, IP literals when bound to every interface (a DNS rebinding
    needs a name), this machine's host name, and ``allow`` (``--allow-host``)."""

    def __init__(self, bind: str, port: int, allow: Iterable[str] = ()) -> None:
        self.port = port
        names = {"localhost", "127.0.0.1", "::1", bind.strip("[]").lower(), *(a.lower() for a in allow)}
        self.any_ip = bind in ("0.0.0.0", "::", "")
        if self.any_ip:  # its own name (no resolver query: getfqdn could ask a DNS server)
            names.add(socket.gethostname().lower())
        self.names = names

    def _ok_host(self, host: str) -> bool:
        host = host.strip().lower()
        if not host:
            return False
        if host.startswith("["):  # [v6]:port
            name, _, rest = host[1:].partition("]")
            port = rest[1:] if rest.startswith(":") else ""
        else:
            name, _, port = host.rpartition(":") if host.count(":") == 1 else (host, "", "")
        if port and port != str(self.port):
            return False
        if name in self.names:
            return True
        if self.any_ip:
            try:
                ipaddress.ip_address(name)
                return True
            except ValueError:
                return False
        return False

    def allows(self, host: str | None, origin: str | None) -> bool:
        """True for a request with these headers (a request without Host is refused)."""
        if host is None or not self._ok_host(host):
            return False
        if origin is None:
            return True
        scheme, sep, rest = origin.partition("://")
        return bool(sep) and scheme == "http" and self._ok_host(rest.split("/")[0])
