"""The telemetry key space and message schema (one place; docs/telemetry.md and the dashboard follow it).

Keys (``<robot>`` = ``[telemetry] robot`` or ``--robot``):

| key | from | rate | payload fields (SI) |
|---|---|---|---|
| ``cableloop/<robot>/state`` | controller | state_rate | tau, mode, p_plan, p_est, v_est, guard_s |
| ``cableloop/<robot>/actuators/<i>`` | controller | state_rate | node, fm (commanded, N), lm, delta (m), state, fault |
| ``cableloop/<robot>/cables`` | controller | state_rate | fa, fb (Eq. 10 predicted, N), margin, min |
| ``cableloop/<robot>/timing`` | controller | timing_rate | period/compute p50/p99/max (µs), misses, cycles |
| ``cableloop/<robot>/events`` | controller | on event | kind (enable, force, guard, estop, disable…), info |
| ``cableloop/<robot>/sim/truth`` | simulator | state_rate | p, pdot, lm, delta, tension_a/b, min_tension, slack |
| ``cableloop/<robot>/config`` | queryable | on query | the loaded config (sections as tables) |
| ``cableloop/<robot>/status`` | queryable | on query | cycles, mode, estop, node states |
| ``cableloop/<robot>/alive`` | liveliness | while up | ``…/alive/controller``, ``…/alive/sim`` |
| ``cableloop/<robot>/nodes/<i>/alive`` | liveliness | while the node's heartbeat is fresh | — |

Every message is one JSON object (zenoh encoding ``application/json``) with
``"v"`` (schema version), ``"t"`` (s, the publisher's clock: simulated time in
lockstep HIL, monotonic otherwise), ``"wall"`` (Unix time the sample was taken, not sent) and ``"robot"``.
JSON because it is readable with ``cableloop echo`` and any zenoh tool and
native to the browser; at 100 Hz a few hundred bytes per message is far
below what zenoh moves on loopback (10,000 puts in 44 ms here), so a binary
encoding buys nothing at these rates.
"""

from __future__ import annotations

import json
import time
from typing import Any

from cableloop.jsonio import jsonable  # strict JSON (NaN/inf → null), shared with --json output

__all__ = ["SCHEMA_VERSION", "PREFIX", "key", "message", "encode", "decode", "KINDS"]

SCHEMA_VERSION = 1
PREFIX = "cableloop"
KINDS = ("state", "actuators", "cables", "timing", "events", "sim/truth", "config", "status", "alive", "nodes")


def key(robot: str, kind: str, *parts: object) -> str:
    """``cableloop/<robot>/<kind>[/<part>…]``."""
    return "/".join([PREFIX, robot, kind, *(str(p) for p in parts)])


RESERVED = ("v", "t", "wall", "robot")


def message(robot: str, t: float, wall: float | None = None, **fields: Any) -> dict[str, Any]:
    """A message with the common header: ``t`` the sample's time on the controller clock (s),
    ``wall`` the wall-clock time (Unix s) the sample was taken (default: now); a field may not
    shadow the header."""
    clash = [k for k in fields if k in RESERVED]
    if clash:
        raise ValueError(f"telemetry field(s) {clash} collide with the message header {RESERVED}")
    return {"v": SCHEMA_VERSION, "t": float(t), "wall": time.time() if wall is None else float(wall), "robot": robot,
            **fields}


def encode(msg: dict[str, Any]) -> bytes:
    return json.dumps(jsonable(msg), allow_nan=False, separators=(",", ":")).encode()


def decode(payload: bytes) -> dict[str, Any]:
    """A message; raises ValueError for anything that is not a v1 cableloop message."""
    try:
        m = json.loads(payload)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"not JSON: {e}") from None
    if not isinstance(m, dict) or m.get("v") != SCHEMA_VERSION:
        raise ValueError(f"not a cableloop v{SCHEMA_VERSION} message")
    return m
