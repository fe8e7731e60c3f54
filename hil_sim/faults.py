"""Fault-injection specs for the simulator: parsed and validated up front.

Syntax, one string each (config ``sim.faults`` or ``--fault``):
``NAME`` or ``NAME:key=value,key=value``.

| name     | keys (defaults)                          | effect |
|----------|------------------------------------------|--------|
| drop     | rate                                     | each frame (either direction) lost with probability ``rate`` |
| delay    | rate, by=0.002 (s)                       | frames held back ``by`` seconds with probability ``rate`` |
| corrupt  | rate, dir=both                           | one random payload bit flipped, probability ``rate`` |
| silent   | node, at=0 (s)                           | node stops sending anything from ``at`` |
| burst    | node, at, duration=0.02 (s)              | node holds back all it sends for ``duration``, then bursts |
| freeze   | node, at=0, sensor=lm                    | that sensor reading stops changing |
| jump     | node, at=0, size=0.001 (m), sensor=lm,   | that sensor reading offset by ``size`` for ``duration`` |
|          | duration=inf (s)                         | (0.001: one frame at 1 kHz) |
| saturate | node, force (N)                          | the actuator's force limit drops to ``force`` |
| break    | cable (e.g. a1, b2), at=0                | that cable segment breaks (carries no force) |
| reboot   | node, at                                 | the node restarts at ``at`` (BOOT, then READY; counters reset) |
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from cableloop.errors import ConfigError

__all__ = ["FaultSpec", "parse_fault", "parse_faults", "FAULT_KEYS", "FAULT_HELP", "CORRUPT_DIRS"]

CORRUPT_DIRS = ("both", "to_nodes", "from_nodes")
SIZE_MAX = 1.0
"""m: the largest sensor jump a fault may inject (beyond every sensor's range)"""

FAULT_KEYS: dict[str, dict[str, float | str | None]] = {
    "drop": {"rate": None},
    "delay": {"rate": None, "by": 0.002},
    "corrupt": {"rate": None, "dir": "both"},
    "silent": {"node": None, "at": 0.0},
    "burst": {"node": None, "at": None, "duration": 0.02},
    "freeze": {"node": None, "at": 0.0, "sensor": "lm"},
    "jump": {"node": None, "at": 0.0, "size": 0.001, "sensor": "lm", "duration": float("inf")},
    "saturate": {"node": None, "force": None},
    "break": {"cable": None, "at": 0.0},
    "reboot": {"node": None, "at": None},
}


FAULT_HELP = ("simulator fault, repeatable: " + "; ".join(
    f"{name}:" + ",".join(k if v is None else f"{k}={v}" for k, v in keys.items()) for name, keys in FAULT_KEYS.items())
    + " (keys without a default are required; docs/hil.md)")


@dataclass(frozen=True)
class FaultSpec:
    name: str
    params: dict[str, float | str] = field(default_factory=dict)

    def __getitem__(self, key: str) -> float | str:
        return self.params[key]


def parse_fault(text: str) -> FaultSpec:
    """Parse one fault string; raises ConfigError naming the bad part."""
    name, _, rest = text.partition(":")
    name = name.strip()
    if name not in FAULT_KEYS:
        raise ConfigError(f"sim.faults: unknown fault {name!r} in {text!r} "
                          f"(expected one of {', '.join(FAULT_KEYS)})")
    allowed = FAULT_KEYS[name]
    params: dict[str, float | str] = {}
    for item in filter(None, (x.strip() for x in rest.split(","))):
        key, eq, val = item.partition("=")
        if not eq or key not in allowed:
            raise ConfigError(f"sim.faults: {text!r}: expected key=value with key in "
                              f"{list(allowed)}, got {item!r}")
        if key in ("sensor", "cable", "dir"):
            params[key] = val
        else:
            try:
                params[key] = float(val)
            except ValueError:
                raise ConfigError(f"sim.faults: {text!r}: {key} expected a number, got {val!r}") from None
    for key, default in allowed.items():
        if key not in params:
            if default is None:
                raise ConfigError(f"sim.faults: {text!r}: missing {key}=…")
            params[key] = default
    if "rate" in params and not 0.0 <= float(params["rate"]) <= 1.0:
        raise ConfigError(f"sim.faults: {text!r}: rate expected in [0, 1]")
    if "node" in params and float(params["node"]) not in (1.0, 2.0, 3.0):
        raise ConfigError(f"sim.faults: {text!r}: node expected 1, 2 or 3 (actuator index)")
    if "sensor" in params and params["sensor"] not in ("lm", "delta"):
        raise ConfigError(f"sim.faults: {text!r}: sensor expected 'lm' or 'delta'")
    if "dir" in params and params["dir"] not in CORRUPT_DIRS:
        raise ConfigError(f"sim.faults: {text!r}: dir expected one of {', '.join(CORRUPT_DIRS)} "
                          "(the frames to the nodes, from the nodes, or both)")
    if "cable" in params:
        c = str(params["cable"])
        if len(c) != 2 or c[0] not in "ab" or c[1] not in "123":
            raise ConfigError(f"sim.faults: {text!r}: cable expected a1..a3 or b1..b3")
    if "duration" in params and not float(params["duration"]) > 0:
        raise ConfigError(f"sim.faults: {text!r}: duration expected > 0 s")
    if "at" in params and not 0 <= float(params["at"]) < 1e6:
        raise ConfigError(f"sim.faults: {text!r}: at expected in [0, 1e6) s")
    for key, v in params.items():  # every magnitude finite (a persistent jump: duration=inf)
        if isinstance(v, float) and not math.isfinite(v) and not (key == "duration" and name == "jump" and v > 0):
            raise ConfigError(f"sim.faults: {text!r}: {key} expected a finite number, got {v}")
    if "size" in params and not abs(float(params["size"])) <= SIZE_MAX:
        raise ConfigError(f"sim.faults: {text!r}: size expected within ±{SIZE_MAX:g} m (the sensors' range)")
    if "by" in params and not 0 < float(params["by"]) <= 1.0:
        raise ConfigError(f"sim.faults: {text!r}: by expected in (0, 1] s")
    if "force" in params and not 0 <= float(params["force"]) <= 1e4:
        raise ConfigError(f"sim.faults: {text!r}: force expected in [0, 1e4] N")
    return FaultSpec(name, params)


def parse_faults(texts: tuple[str, ...] | list[str]) -> tuple[FaultSpec, ...]:
    return tuple(parse_fault(t) for t in texts)
