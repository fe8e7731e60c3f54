"""``cableloop foxglove``: the zenoh key space as a Foxglove WebSocket server (foxglove-sdk).

Every ``cableloop/<robot>/<kind>`` sample becomes a JSON message on the topic
``/<robot>/<kind>`` with the kind's JSON Schema (:mod:`telemetry.jsonschema`), stamped with the
sample's own ``wall`` time. Two derived topics per robot:

- ``/<robot>/nodes``: every node's state by name (BOOT, READY, ENABLED, FAULT) and fault, from
  the actuators samples, for a state-transition panel;
- ``/<robot>/scene`` (``foxglove.SceneUpdate``, frame ``world``): the pulleys Ai/Bi (red), the
  estimated end effector (blue), the plant's (orange, HIL), the plan (grey) and the 2n cables from
  the end effector to its pulleys, drawn red when Eq. 10's predicted tension is below the margin,
  so the 3D panel shows the mechanism moving.

Foxglove and PlotJuggler (its Foxglove WebSocket source) connect to ``ws://HOST:PORT``. The
server is read-only (no client publishing, no services). Network input is bounded as for the
dashboard (:mod:`telemetry.guard`).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

from cableloop.config import TelemetrySection
from cableloop.errors import ConfigError
from cableloop.telemetry.configs import ConfigAsker
from cableloop.telemetry.guard import decode_untrusted, robot_name
from cableloop.telemetry.jsonschema import kind_of, schema_for
from cableloop.telemetry.schema import PREFIX

__all__ = ["Bridge", "serve", "pulleys_of", "NODE_STATES", "MAX_ROBOTS"]

log = logging.getLogger(__name__)

NODE_STATES = ("BOOT", "READY", "ENABLED", "FAULT")
MAX_ROBOTS = 32
"""robots bridged at once: a new name beyond forgets the least recently heard of (its channels closed)"""
MAX_TOPICS_PER_ROBOT = 24


def need_foxglove() -> Any:
    try:
        import foxglove
    except ImportError:
        raise ConfigError("cableloop foxglove needs foxglove-sdk: pip install 'cableloop[foxglove]'") from None
    return foxglove


def pulleys_of(config: dict[str, Any]) -> tuple[list[list[float]], list[list[float]]] | None:
    """The pulley points (Ai, Bi; m, 3D, z = 0 for planar) of a ``config`` queryable's payload:
    ``[mechanism] pulleys_a/pulleys_b`` as given, or the paper's layouts of ``size`` (Fig. 3 planar
    square, Fig. 4 octahedron)."""
    mech = (config.get("config") or {}).get("mechanism") or {}
    kind, size = mech.get("kind"), mech.get("size")
    a, b = mech.get("pulleys_a"), mech.get("pulleys_b")
    if not (isinstance(a, list) and isinstance(b, list)):
        if not isinstance(size, int | float) or kind not in ("planar", "spatial"):
            return None
        r = float(size)
        if kind == "planar":
            a, b = [[r, r], [-r, r]], [[-r, -r], [r, -r]]
        else:
            a = [[r, 0, 0], [0, r, 0], [0, 0, r]]
            b = [[-x for x in p] for p in a]

    pa, pb = [_p3(p) for p in a], [_p3(p) for p in b]
    if any(p is None for p in pa + pb) or len(pa) != len(pb):
        return None
    return pa, pb  # type: ignore[return-value]


def _p3(v: Any) -> list[float] | None:
    if isinstance(v, list) and 2 <= len(v) <= 3 and all(isinstance(x, int | float) for x in v):
        return [float(x) for x in v] + [0.0] * (3 - len(v))
    return None


@dataclass
class _Robot:
    channels: dict[str, Any] = field(default_factory=dict)
    pulleys: tuple[list[list[float]], list[list[float]]] | None = None
    margin: float | None = None
    tensions: tuple[list[Any], list[Any]] | None = None
    truth: list[float] | None = None
    nodes: dict[int, dict[str, Any]] = field(default_factory=dict)


class Bridge:
    """Samples in (:meth:`on_sample`, :meth:`on_config`), Foxglove channels out, in ``context``."""

    def __init__(self, context: Any, max_robots: int = MAX_ROBOTS) -> None:
        self.fg = need_foxglove()
        self.ctx = context
        self.max_robots = max_robots
        self.robots: OrderedDict[str, _Robot] = OrderedDict()
        self.lock = threading.Lock()
        self.counts = {"forwarded": 0, "scenes": 0, "rejected_names": 0, "rejected_payloads": 0,
                       "evicted_robots": 0, "dropped_topics": 0}

    # ---------------------------------------------------------------- robots
    def _robot(self, name: str) -> tuple[_Robot, bool]:
        r = self.robots.get(name)
        new = r is None
        if r is None:
            r = self.robots[name] = _Robot()
            while len(self.robots) > self.max_robots:
                _, old = self.robots.popitem(last=False)
                for ch in old.channels.values():
                    ch.close()
                self.counts["evicted_robots"] += 1
        self.robots.move_to_end(name)
        return r, new

    def _channel(self, r: _Robot, topic: str, kind: str) -> Any:
        ch = r.channels.get(topic)
        if ch is None:
            if len(r.channels) >= MAX_TOPICS_PER_ROBOT:
                return None
            if kind == "scene":
                from foxglove.channels import SceneUpdateChannel

                ch = SceneUpdateChannel(topic, context=self.ctx)
            else:
                ch = self.fg.Channel(topic, schema=schema_for(kind), message_encoding="json", context=self.ctx)
            r.channels[topic] = ch
        return ch

    # ---------------------------------------------------------------- input
    def on_sample(self, key: str, payload: bytes) -> str | None:
        """Forward one zenoh sample; returns the robot's name when it was new (to ask its config)."""
        name = robot_name(key)
        if name is None:
            self.counts["rejected_names"] += 1
            return None
        try:
            msg = decode_untrusted(payload)
        except ValueError:
            self.counts["rejected_payloads"] += 1
            return None
        kind = kind_of(key)
        if kind in ("config", "status", "alive", "nodes"):
            return None  # queryables and liveliness are not streams; nodes is derived below
        with self.lock:
            r, new = self._robot(name)
            wall = msg.get("wall")
            ns = int(wall * 1e9) if isinstance(wall, int | float) and 0 < wall < 1e11 else time.time_ns()
            topic = "/" + "/".join(key.split("/")[1:])
            ch = self._channel(r, topic, kind)
            if ch is None:
                self.counts["dropped_topics"] += 1
                return name if new else None
            ch.log(msg, log_time=ns)
            self.counts["forwarded"] += 1
            if kind == "cables":
                fa, fb = msg.get("fa"), msg.get("fb")
                if isinstance(fa, list) and isinstance(fb, list):
                    r.tensions = (fa, fb)
                if isinstance(msg.get("margin"), int | float):
                    r.margin = float(msg["margin"])
            elif kind == "sim/truth":
                r.truth = _p3(msg.get("p"))
            elif kind == "actuators":
                node, st = msg.get("node"), msg.get("state")
                if isinstance(node, int) and not isinstance(node, bool) and 0 <= node < 64:
                    r.nodes[node] = {"state": st, "fault": msg.get("fault"),
                                     "state_name": NODE_STATES[st] if isinstance(st, int) and 0 <= st < 4 else None}
                    nch = self._channel(r, f"/{name}/nodes", "nodes")
                    if nch is not None:
                        nch.log({"v": msg.get("v"), "t": msg.get("t"), "wall": wall, "robot": name,
                                 "nodes": {str(k): v for k, v in sorted(r.nodes.items())}}, log_time=ns)
            elif kind == "state":
                self._scene(name, r, msg, ns)
        return name if new else None

    def on_config(self, robot: str, msg: dict[str, Any]) -> None:
        with self.lock:
            r = self.robots.get(robot)
            if r is not None:
                r.pulleys = pulleys_of(msg)
                margin = ((msg.get("config") or {}).get("control") or {}).get("tension_margin")
                if isinstance(margin, int | float) and r.margin is None:
                    r.margin = float(margin)

    # ---------------------------------------------------------------- scene
    def _scene(self, name: str, r: _Robot, msg: dict[str, Any], ns: int) -> None:
        from foxglove import messages as fm

        est, plan = _p3(msg.get("p_est")), _p3(msg.get("p_plan"))
        if est is None:
            return
        size = 0.02
        if r.pulleys is not None:
            span = max(abs(x) for p in r.pulleys[0] + r.pulleys[1] for x in p)
            size = max(0.005, 0.04 * span)

        def sphere(p: list[float], c: tuple[float, float, float], s: float) -> Any:
            return fm.SpherePrimitive(pose=fm.Pose(position=fm.Vector3(x=p[0], y=p[1], z=p[2]),
                                             orientation=fm.Quaternion(w=1.0)),
                                   size=fm.Vector3(x=s, y=s, z=s), color=fm.Color(r=c[0], g=c[1], b=c[2], a=1.0))

        spheres = [sphere(est, (0.1, 0.35, 0.8), size)]
        if plan is not None:
            spheres.append(sphere(plan, (0.6, 0.6, 0.6), 0.6 * size))
        if r.truth is not None:
            spheres.append(sphere(r.truth, (1.0, 0.5, 0.0), 0.8 * size))
        lines = []
        if r.pulleys is not None:
            pa, pb = r.pulleys
            spheres += [sphere(p, (0.8, 0.15, 0.15), 0.7 * size) for p in pa + pb]
            fa, fb = r.tensions or ([], [])
            for pulleys, forces in ((pa, fa), (pb, fb)):
                for i, p in enumerate(pulleys):
                    f = forces[i] if i < len(forces) else None
                    low = isinstance(f, int | float) and r.margin is not None and f < r.margin
                    col = fm.Color(r=0.9, g=0.1, b=0.1, a=1.0) if low else fm.Color(r=0.2, g=0.2, b=0.2, a=1.0)
                    lines.append(fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineList, thickness=2.0,
                                               scale_invariant=True, color=col,
                                               points=[fm.Point3(x=est[0], y=est[1], z=est[2]),
                                                       fm.Point3(x=p[0], y=p[1], z=p[2])]))
        ent = fm.SceneEntity(timestamp=fm.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000), frame_id="world",
                          id="mechanism", spheres=spheres, lines=lines)
        ch = self._channel(r, f"/{name}/scene", "scene")
        if ch is not None:
            ch.log(fm.SceneUpdate(entities=[ent]), log_time=ns)
            self.counts["scenes"] += 1


def serve(sec: TelemetrySection, host: str, port: int, stop: threading.Event) -> dict[str, Any]:
    """Bridge until ``stop`` is set; returns the counts, robots and the port served."""
    fg = need_foxglove()
    ctx = fg.Context()
    bridge = Bridge(ctx)
    try:
        server = fg.start_server(name="cableloop", host=host, port=port, context=ctx)
    except Exception as e:  # port in use, bad address
        raise ConfigError(f"--port: cannot serve Foxglove WebSocket on {host}:{port}: {e}") from None
    from cableloop.telemetry.session import open_session

    served = server.port
    try:
        with open_session(sec) as s:
            asker = ConfigAsker(s, bridge.on_config, stop, MAX_ROBOTS)

            def on_sample(sample: Any) -> None:
                new = bridge.on_sample(str(sample.key_expr), sample.payload.to_bytes())
                if new is not None:
                    asker.ask(new)

            sub = s.declare_subscriber(f"{PREFIX}/**", on_sample)
            asker.start()
            print(f"foxglove websocket on ws://{host}:{served} (zenoh connect {list(sec.connect)}, "
                  f"listen {list(sec.listen)})", flush=True)
            stop.wait()
            sub.undeclare()
            asker.join()
    finally:
        server.stop()
    with bridge.lock:
        return {"port": served, "robots": list(bridge.robots),
                "topics": sorted(t for r in bridge.robots.values() for t in r.channels), **bridge.counts}
