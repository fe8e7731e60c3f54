"""JSON Schemas of the telemetry messages (:mod:`telemetry.schema`'s table), for the tools that
want a typed channel: Foxglove channels (``cableloop foxglove``) and MCAP recordings
(``cableloop record FILE.mcap``). One schema per kind; unknown kinds get the header only, so a
newer publisher's extra keys still record."""

from __future__ import annotations

import json
from typing import Any

__all__ = ["kind_of", "schema_for", "schema_name", "schema_bytes"]

_NUM: dict[str, Any] = {"type": ["number", "null"]}


def _vec(desc: str) -> dict[str, Any]:
    return {"type": "array", "items": _NUM, "description": desc}


def _num(desc: str) -> dict[str, Any]:
    return {**_NUM, "description": desc}


HEADER: dict[str, Any] = {
    "v": {"type": "integer", "description": "schema version"},
    "t": {"type": "number", "description": "s, the sample's time on the controller clock"},
    "wall": {"type": "number", "description": "Unix s when the sample was taken"},
    "robot": {"type": "string"},
}

FIELDS: dict[str, dict[str, Any]] = {
    "state": {"tau": _num("s, plan time"), "mode": {"type": "integer", "description": "0 disabled, 1 force, 2 hold"},
              "p_plan": _vec("m, planned end-effector position"), "p_est": _vec("m, estimated position (EKF)"),
              "v_est": _vec("m/s, estimated velocity"), "guard_s": _num("tension guard's scale s of fm")},
    "actuators": {"node": {"type": "integer"}, "fm": _num("N, commanded actuator force"),
                  "lm": _num("m, actuator displacement"), "delta": _num("m, spring deflection"),
                  "state": {"type": "integer", "description": "0 BOOT, 1 READY, 2 ENABLED, 3 FAULT"},
                  "fault": {"type": "integer"}},
    "cables": {"fa": _vec("N, Eq. 10 predicted tensions of the a-cables"),
               "fb": _vec("N, Eq. 10 predicted tensions of the b-cables"),
               "margin": _num("N, the minimum tension kept"), "min": _num("N, the lowest predicted tension")},
    "timing": {"misses": {"type": "integer"}, "cycles": {"type": "integer"}, "window": {"type": "integer"},
               "period_p50_us": _NUM, "period_p99_us": _NUM, "period_max_us": _NUM,
               "compute_p50_us": _NUM, "compute_p99_us": _NUM, "telemetry_dropped": {"type": "integer"}},
    "events": {"kind": {"type": "string"}, "info": {"type": "object"}},
    "sim/truth": {"p": _vec("m, the plant's end-effector position"), "pdot": _vec("m/s"),
                  "lm": _vec("m"), "delta": _vec("m"), "tension_a": _vec("N, plant cable tensions"),
                  "tension_b": _vec("N"), "min_tension": _num("N"), "slack_events": {"type": "integer"}},
    "nodes": {"nodes": {"type": "object", "description": "node id → {state, state_name, fault}"}},
}

def kind_of(key: str) -> str:
    """``state`` of ``cableloop/<robot>/state``; ``actuators`` of ``…/actuators/2``; ``sim/truth``."""
    parts = key.split("/")[2:]
    if not parts:
        return ""
    if parts[0] == "sim" and len(parts) > 1:
        return "sim/" + parts[1]
    return parts[0]


def schema_name(kind: str) -> str:
    return "cableloop." + (kind.replace("/", ".") or "message")


def schema_for(kind: str) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12 subset) of a message of ``kind``."""
    return {"title": schema_name(kind), "type": "object", "properties": {**HEADER, **FIELDS.get(kind, {})},
            "required": ["v", "t", "wall", "robot"]}


def schema_bytes(kind: str) -> bytes:
    return json.dumps(schema_for(kind), separators=(",", ":")).encode()
