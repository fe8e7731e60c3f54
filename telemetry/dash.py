"""``cableloop dash``: a live web dashboard of every robot on the zenoh network.

One zenoh subscriber (``cableloop/**``) and one liveliness subscriber feed
every browser through Server-Sent Events (``/events``, batches every 50 ms);
when a robot first appears its ``config`` queryable is asked for the pulley
geometry (the workspace drawn behind the path). Served by the standard
library's threading HTTP server on 127.0.0.1 by default; read-only: nothing
the page does reaches the robots.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import deque
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

from cableloop.config import TelemetrySection
from cableloop.errors import ConfigError
from cableloop.telemetry.schema import PREFIX, decode
from cableloop.telemetry.session import open_session

__all__ = ["serve", "Hub"]

log = logging.getLogger(__name__)
STATIC = Path(__file__).with_name("static")


class Hub:
    """Fan-out of decoded samples to the connected browsers (bounded per client)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.clients: list[deque] = []
        self.samples = 0
        self.n_clients = 0
        self.configs: dict[str, Any] = {}
        self.alive: set[str] = set()
        self.history: deque = deque(maxlen=200)  # events and the latest timing, for late-joining pages

    def add_client(self) -> deque:
        q: deque = deque(maxlen=5000)
        with self.lock:
            self.clients.append(q)
            self.n_clients += 1
            for robot, cfg in self.configs.items():
                q.append({"key": f"{PREFIX}/{robot}/config", "msg": cfg})
            q.append({"key": "alive", "msg": sorted(self.alive)})
            q.extend(self.history)
        return q

    def remove_client(self, q: deque) -> None:
        with self.lock:
            if q in self.clients:
                self.clients.remove(q)

    def push(self, item: dict[str, Any]) -> None:
        with self.lock:
            self.samples += 1
            if item["key"].endswith("/events"):
                self.history.append(item)
            for q in self.clients:
                q.append(item)


def _handler(hub: Hub, stop: threading.Event):
    class H(BaseHTTPRequestHandler):
        def log_message(self, fmt: str, *a: Any) -> None:  # quiet
            log.debug(fmt, *a)

        def _static(self, name: str, ctype: str) -> None:
            body = (STATIC / name).read_bytes()
            self.send_response(200)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def do_GET(self) -> None:  # noqa: N802
            if self.path in ("/", "/index.html"):
                return self._static("index.html", "text/html; charset=utf-8")
            if self.path == "/dash.js":
                return self._static("dash.js", "text/javascript; charset=utf-8")
            if self.path == "/api/status":
                body = json.dumps({"samples": hub.samples, "robots": sorted(hub.configs),
                                   "alive": sorted(hub.alive)}).encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)
                return
            if self.path == "/events":
                self.send_response(200)
                self.send_header("Content-Type", "text/event-stream")
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                q = hub.add_client()
                try:
                    while not stop.is_set():
                        batch: list[Any] = []
                        while q and len(batch) < 2000:
                            batch.append(q.popleft())
                        if batch:
                            self.wfile.write(b"data: " + json.dumps(batch).encode() + b"\n\n")
                        else:
                            self.wfile.write(b": keep-alive\n\n")
                        self.wfile.flush()
                        time.sleep(0.05)
                except (BrokenPipeError, ConnectionResetError):
                    pass
                finally:
                    hub.remove_client(q)
                return
            self.send_error(404)

    return H


def serve(sec: TelemetrySection, host: str, port: int, stop: threading.Event) -> dict[str, Any]:
    """Serve until ``stop`` is set; returns {samples, clients}."""
    hub = Hub()
    try:
        httpd = ThreadingHTTPServer((host, port), _handler(hub, stop))
    except OSError as e:
        raise ConfigError(f"--port: cannot serve on {host}:{port}: {e}") from None
    httpd.daemon_threads = True
    asked: set[str] = set()
    with open_session(sec) as s:
        def ask_config(robot: str) -> None:
            try:
                for rep in s.get(f"{PREFIX}/{robot}/config", timeout=2.0):
                    if rep.ok is not None:
                        msg = decode(rep.ok.payload.to_bytes())
                        hub.configs[robot] = msg
                        hub.push({"key": f"{PREFIX}/{robot}/config", "msg": msg})
            except Exception as e:  # a robot without a queryable (a bare simulator): no workspace drawn
                log.info("no config from %s: %s", robot, e)

        def on_sample(sample) -> None:
            k = str(sample.key_expr)
            try:
                msg = decode(sample.payload.to_bytes())
            except ValueError:
                return
            robot = k.split("/")[1] if k.count("/") >= 2 else ""
            if robot and robot not in asked:
                asked.add(robot)
                threading.Thread(target=ask_config, args=(robot,), daemon=True).start()
            hub.push({"key": k, "msg": msg})

        def on_alive(sample) -> None:
            k = str(sample.key_expr)
            if str(sample.kind).endswith("DELETE"):
                hub.alive.discard(k)
            else:
                hub.alive.add(k)
            hub.push({"key": "alive", "msg": sorted(hub.alive)})

        sub = s.declare_subscriber(f"{PREFIX}/**", on_sample)
        live = s.liveliness().declare_subscriber(f"{PREFIX}/**", on_alive, history=True)
        t = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.1}, daemon=True)
        t.start()
        print(f"dashboard on http://{host}:{httpd.server_address[1]}/ (zenoh connect {list(sec.connect)}, "
              f"listen {list(sec.listen)})", flush=True)
        stop.wait()
        httpd.shutdown()
        httpd.server_close()
        sub.undeclare()
        live.undeclare()
    return {"samples": hub.samples, "clients": hub.n_clients, "robots": sorted(hub.configs)}
