"""Loopback-only zenoh endpoints for tests (never any other address)."""

from __future__ import annotations

import socket
import time

from cableloop.config import TelemetrySection


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def listener(port: int, **kw) -> TelemetrySection:
    return TelemetrySection(enabled=True, listen=(endpoint(port),), **kw)


def connector(port: int, **kw) -> TelemetrySection:
    return TelemetrySection(enabled=True, connect=(endpoint(port),), **kw)


def wait_for(pred, timeout: float = 10.0, step: float = 0.05) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return pred()
