"""``cableloop dash``: a live web dashboard of every robot on the zenoh network.

One zenoh subscriber (``cableloop/**``) and one liveliness subscriber feed
every browser through Server-Sent Events (``/events``, batches every 50 ms);
when a robot first appears its ``config`` queryable is asked for the pulley
geometry (the workspace drawn behind the path), by one worker thread. Served by
the standard library's threading HTTP server on 127.0.0.1 by default; read-only:
nothing the page does reaches the robots. Untrusted input is bounded by
:mod:`telemetry.guard`: names and payloads from the network, Host and Origin of
requests; at most ``MAX_CLIENTS`` pages and ``MAX_ROBOTS`` robots (the least
recently heard of is forgotten), every refusal counted in ``/api/status``.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import OrderedDict, deque
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

from cableloop.config import TelemetrySection
from cableloop.errors import ConfigError
from cableloop.telemetry.configs import ConfigAsker
from cableloop.telemetry.guard import HostCheck, decode_untrusted, robot_name
from cableloop.telemetry.schema import PREFIX
from cableloop.telemetry.session import open_session

__all__ = ["serve", "Hub"]

log = logging.getLogger(__name__)
STATIC = Path(__file__).with_name("static")


MAX_CLIENTS = 16
"""pages served at once: a new one beyond ends the oldest's stream"""
MAX_ROBOTS = 32
"""robots followed at once: a new name beyond forgets the least recently heard of"""
HISTORY_S = 10.0
"""s of each robot's stream a page opened later is sent first (its plots start filled)"""
HISTORY_ITEMS = 8000
"""samples of history kept per robot at most (10 s of a 1 kHz loop's decimated streams is ~6000)"""
CLIENT_QUEUE = 20000
"""samples waiting for one page at most (the oldest beyond are dropped for that page)"""
HISTORY_SENT = 15000
"""history samples a page is sent when it opens, shared evenly by the robots (each its newest)"""


class Hub:
    """Fan-out of decoded samples to the connected browsers (bounded per client, in clients and
    in robots)."""

    def __init__(self, max_clients: int = MAX_CLIENTS, max_robots: int = MAX_ROBOTS) -> None:
        self.lock = threading.Lock()
        self.clients: list[deque] = []
        self.samples = 0
        self.n_clients = 0
        self.max_clients, self.max_robots = max_clients, max_robots
        self.configs: dict[str, Any] = {}
        self.alive: set[str] = set()
        self.robots: OrderedDict[str, None] = OrderedDict()  # least recently heard of first
        self.history: deque = deque(maxlen=200)  # events, for late-joining pages
        self.recent: dict[str, deque] = {}  # robot → its last HISTORY_S of stream samples
        self.counts = {"rejected_names": 0, "rejected_payloads": 0, "rejected_requests": 0,
                       "evicted_clients": 0, "evicted_robots": 0}

    def add_client(self) -> deque:
        q: deque = deque(maxlen=CLIENT_QUEUE)
        with self.lock:
            while len(self.clients) >= self.max_clients:
                old = self.clients.pop(0)
                old.append(None)  # ends that stream
                self.counts["evicted_clients"] += 1
            self.clients.append(q)
            self.n_clients += 1
            for robot, cfg in self.configs.items():
                q.append({"key": f"{PREFIX}/{robot}/config", "msg": cfg})
            q.append({"key": "alive", "msg": sorted(self.alive)})
            share = HISTORY_SENT // max(1, len(self.recent))
            for items in self.recent.values():  # streams first: an event (a stop, the summary) is newer
                q.extend(list(items)[-share:])
            q.extend(self.history)
        return q

    def remove_client(self, q: deque) -> None:
        with self.lock:
            if q in self.clients:
                self.clients.remove(q)

    def heard(self, robot: str) -> bool:
        """Note ``robot`` as heard of now; True if it is new (forgetting the least recently heard
        of beyond ``max_robots``)."""
        with self.lock:
            new = robot not in self.robots
            self.robots[robot] = None
            self.robots.move_to_end(robot)
            while len(self.robots) > self.max_robots:
                old, _ = self.robots.popitem(last=False)
                self.configs.pop(old, None)
                self.recent.pop(old, None)
                self.counts["evicted_robots"] += 1
            return new

    def count(self, what: str) -> None:
        with self.lock:
            self.counts[what] += 1

    def push(self, item: dict[str, Any], robot: str | None = None) -> None:
        """Fan ``item`` out; a stream sample of ``robot`` is also kept for pages opened later."""
        with self.lock:
            self.samples += 1
            if item["key"].endswith("/events"):
                self.history.append(item)
            elif robot is not None and robot in self.robots and not item["key"].endswith("/config"):
                items = self.recent.setdefault(robot, deque(maxlen=HISTORY_ITEMS))
                items.append(item)
                t = item["msg"].get("t")
                while isinstance(t, int | float) and len(items) > 1:
                    t0 = items[0]["msg"].get("t")
                    if isinstance(t0, int | float) and 0 <= t - t0 <= HISTORY_S:  # t < t0: a new run
                        break
                    items.popleft()
            for q in self.clients:
                q.append(item)


def _handler(hub: Hub, stop: threading.Event, hosts: HostCheck, zenoh_desc: str = ""):
    class H(BaseHTTPRequestHandler):
        def log_message(self, fmt: str, *a: Any) -> None:  # quiet
            log.debug(fmt, *a)

        def _refused(self) -> bool:
            if hosts.allows(self.headers.get("Host"), self.headers.get("Origin")):
                return False
            hub.count("rejected_requests")
            self.send_error(403, "Host or Origin not allowed (cableloop dash --allow-host NAME)")
            return True

        def _static(self, name: str, ctype: str) -> None:
            body = (STATIC / name).read_bytes()
            self.send_response(200)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def do_GET(self) -> None:  # noqa: N802
            if self._refused():
                return None
            if self.path in ("/", "/index.html"):
                return self._static("index.html", "text/html; charset=utf-8")
            if self.path == "/dash.js":
                return self._static("dash.js", "text/javascript; charset=utf-8")
            if self.path == "/api/status":
                with hub.lock:
                    body = json.dumps({"samples": hub.samples, "robots": sorted(hub.configs), "heard": list(hub.robots),
                                       "alive": sorted(hub.alive), "clients": len(hub.clients),
                                       "zenoh": zenoh_desc,
                                       **hub.counts}).encode()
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
                        if batch and batch[-1] is None:  # evicted by a newer page
                            break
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


def _describe(sec: TelemetrySection) -> str:
    """Where this dashboard's zenoh session waits for robots, in words for the page."""
    parts = [f"listening on {', '.join(sec.listen)}" if sec.listen else "",
             f"connected to {', '.join(sec.connect)}" if sec.connect else "",
             f"config {sec.zenoh_config}" if sec.zenoh_config else "",
             "multicast scouting" if sec.multicast_scouting else ""]
    said = "; ".join(p for p in parts if p)
    return said or ("no endpoint (no robot can reach it: start with --zenoh-listen tcp/127.0.0.1:7447 and run "
                    "the robot with --zenoh-connect tcp/127.0.0.1:7447)")


def serve(sec: TelemetrySection, host: str, port: int, stop: threading.Event,
          allow_hosts: tuple[str, ...] = ()) -> dict[str, Any]:
    """Serve until ``stop`` is set; returns {samples, clients, robots, and the refusal counts}.
    ``allow_hosts``: more Host names the page may be reached by (:class:`HostCheck`)."""
    hub = Hub()
    hosts = HostCheck(host, port, allow_hosts)
    try:
        httpd = ThreadingHTTPServer((host, port), _handler(hub, stop, hosts, _describe(sec)))
    except OSError as e:
        raise ConfigError(f"--port: cannot serve on {host}:{port}: {e}") from None
    hosts.port = httpd.server_address[1]
    httpd.daemon_threads = True
    with open_session(sec) as s:
        def on_config(robot: str, msg: dict[str, Any]) -> None:
            hub.configs[robot] = msg
            hub.push({"key": f"{PREFIX}/{robot}/config", "msg": msg})

        asker = ConfigAsker(s, on_config, stop, MAX_ROBOTS)

        def on_sample(sample) -> None:
            k = str(sample.key_expr)
            robot = robot_name(k)
            if robot is None:
                hub.count("rejected_names")
                return
            try:
                msg = decode_untrusted(sample.payload.to_bytes())
            except ValueError:
                hub.count("rejected_payloads")
                return
            if hub.heard(robot):
                asker.ask(robot)
            hub.push({"key": k, "msg": msg}, robot)

        def on_alive(sample) -> None:
            k = str(sample.key_expr)
            if robot_name(k) is None:
                hub.count("rejected_names")
                return
            with hub.lock:
                if str(sample.kind).endswith("DELETE"):
                    hub.alive.discard(k)
                elif len(hub.alive) < 8 * MAX_ROBOTS:
                    hub.alive.add(k)
                alive = sorted(hub.alive)
            hub.push({"key": "alive", "msg": alive})

        sub = s.declare_subscriber(f"{PREFIX}/**", on_sample)
        live = s.liveliness().declare_subscriber(f"{PREFIX}/**", on_alive, history=True)
        asker.start()
        t = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.1}, daemon=True)
        t.start()
        print(f"dashboard on http://{host}:{httpd.server_address[1]}/ (zenoh connect {list(sec.connect)}, "
              f"listen {list(sec.listen)})", flush=True)
        stop.wait()
        httpd.shutdown()
        httpd.server_close()
        sub.undeclare()
        live.undeclare()
        asker.join()
    return {"samples": hub.samples, "clients": hub.n_clients, "robots": sorted(hub.configs), **hub.counts}
