"""TOML configuration: one typed, validated value per file.

Every section is a frozen dataclass whose fields carry their own checks
(``_spec``). ``load_config`` reads the whole file, rejects unknown keys, wrong
types, missing values and out-of-range numbers with a :class:`ConfigError`
naming the key, and only then returns: nothing runs on a half-valid config.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cableloop.errors import ConfigError
from cableloop.textio import read_text

__all__ = [
    "ConfigError",
    "MechanismSection",
    "SpringSection",
    "CanSection",
    "ControlSection",
    "SimSection",
    "Config",
    "load_config",
    "apply_plant",
    "parse_config",
    "per_actuator",
    "actuator_count",
    "PerActuator",
    "plant_config",
    "read_toml",
]


Check = Callable[[Any], str | None]


def _spec(
    kind: str,
    *,
    default: Any = dataclasses.MISSING,
    check: Check | None = None,
    choices: tuple[str, ...] | None = None,
    doc: str = "",
) -> Any:
    """Field with a TOML type (``float``, ``int``, ``bool``, ``str``,
    ``points``, ``ints``, ``strs``, ``float_or_null``) and an optional check
    that returns a message when the value is bad."""
    meta = {"kind": kind, "check": check, "choices": choices, "doc": doc}
    if default is dataclasses.MISSING:
        return field(metadata=meta)
    if isinstance(default, (list, dict, tuple)):
        return field(default_factory=lambda: default, metadata=meta)
    return field(default=default, metadata=meta)


SLEW_MIN = 100.0
"""N/s, the smallest ``[control] correction_slew`` (0.1 N a cycle at 1 kHz; a tracking run's correction
moves 0.14-0.3 N a cycle, p50)"""
NOTCH_WIDTH_MAX = 2.0
"""the widest ``[control] cable_notch_width`` (relative -3 dB width): at 2 the notch's band reaches down to
0.4 of the cable mode"""


def positive(v: float) -> str | None:
    return None if v > 0 else "expected a positive number"


def non_negative(v: float) -> str | None:
    return None if v >= 0 else "expected a number >= 0"


def slew_rate(v: float) -> str | None:
    return None if v == 0 or v >= SLEW_MIN else (f"expected 0 (no limit) or at least {SLEW_MIN:g} N/s: below that "
                                                 "the feedback cannot follow a normal run's correction")


def notch_width(v: float) -> str | None:
    return None if 0 <= v <= NOTCH_WIDTH_MAX else (f"expected a number in [0, {NOTCH_WIDTH_MAX:g}]: a wider notch "
                                                   "takes phase from the feedback's own band")


def unit_interval(v: float) -> str | None:
    return None if 0 <= v <= 1 else "expected a number in [0, 1]"


def each(check: Check) -> Check:
    """``check`` applied to a number or to every number of a per-actuator list."""
    def run(v: Any) -> str | None:
        for x in (v if isinstance(v, tuple) else (v,)):
            msg = check(x)
            if msg:
                return msg
        return None
    return run


PerActuator = float | tuple[float, ...]
"""a number for every actuator/loop/node alike, or a list with one number per actuator"""


@dataclass(frozen=True)
class MechanismSection:
    """Geometry and masses (paper section 2; symbols r/a, mp, mm)."""

    kind: str = _spec("str", choices=("planar", "spatial"), doc="2-DOF square (Fig. 3) or 3-DOF octahedron (Fig. 4)")
    size: float = _spec("float", check=positive, doc="m: r (planar half side) or a (spatial half diagonal)")
    end_effector_mass: float = _spec("float", check=positive, doc="kg, mp")
    actuator_mass: PerActuator = _spec("per_actuator", check=each(positive),
                                       doc="kg, mm (each actuator; a list: per actuator)")
    pulleys_a: tuple[tuple[float, ...], ...] | None = _spec(
        "points", default=None, doc="m, pulley A_i of loop i (unset: the paper's symmetric layout of size)")
    pulleys_b: tuple[tuple[float, ...], ...] | None = _spec(
        "points", default=None, doc="m, pulley B_i (give both or neither)")


@dataclass(frozen=True)
class SpringSection:
    """Spring law fs = fo + k·δ (Eq. 4)."""

    preload: PerActuator = _spec("per_actuator", check=each(positive), doc="N, fo (a list: per loop)")
    stiffness: PerActuator = _spec("per_actuator", default=0.0,
                                   doc="N/m, k (0: constant-force spring; a list: per loop)")


@dataclass(frozen=True)
class CanSection:
    """Bus to the actuator nodes (python-can interface name and channel)."""

    interface: str | None = _spec("str", default=None,
                                  doc="python-can interface, e.g. socketcan, pcan, kvaser, udp_multicast (default: "
                                      "python-can's own configuration, CAN_INTERFACE or ~/.canrc, else virtual)")
    channel: str | None = _spec("str", default=None, doc="e.g. can0, vcan0, PCAN_USBBUS1 (default: as interface)")
    bitrate: int = _spec("int", default=1_000_000, check=positive, doc="bit/s (arbitration phase)")
    fd: bool = _spec("bool", default=False, doc="send CAN FD frames (with bit-rate switch)")
    data_bitrate: int = _spec("int", default=2_000_000, check=positive, doc="bit/s of the CAN FD data phase")
    node_ids: tuple[int, ...] | None = _spec("ints", default=None, doc="node id of actuator i (1..3)")
    heartbeat_timeout: float = _spec("float", default=0.25, check=positive, doc="s")
    command_timeout: float = _spec("float", default=0.050, check=positive,
                                   doc="s, node watchdog: no CMD for this long and a node goes to its safe state")
    status_period: float = _spec("float", default=0.050, check=positive, doc="s, node STATUS frame")
    safe_decel: float = _spec("float", default=12.0, check=positive,
                              doc="m/s^2, a node entering its safe state in motion brakes its carriage at this "
                                  "rate to rest, then holds (PROTOCOL.md, Safe state)")
    safe_ramp: float = _spec("float", default=0.05, check=positive,
                             doc="s, the safe state builds its braking up over this time (no step in acceleration)")


@dataclass(frozen=True)
class ControlSection:
    """Real-time loop, gains, estimator and guards."""

    rate: float = _spec("float", default=1000.0, check=positive, doc="Hz")
    timing: str = _spec("str", default="sleep_spin", choices=("sleep", "sleep_spin", "spin"),
                        doc="wait for each deadline: sleep, sleep then spin spin_window, or spin")
    spin_window: float = _spec("float", default=0.0015, check=non_negative, doc="s")
    grid_phase: float = _spec("float", default=0.5, check=unit_interval,
                              doc="SYNCs at (k + grid_phase)·T of CLOCK_MONOTONIC: away from the kernel's tick")
    kp: float = _spec("float", default=1600.0, check=non_negative, doc="1/s^2, position gain")
    kd: float = _spec("float", default=80.0, check=non_negative, doc="1/s, velocity gain")
    tension_margin: float = _spec("float", default=0.5, check=non_negative, doc="N, min cable force")
    force_limit: float = _spec("float", default=150.0, check=positive, doc="N, |fm| max")
    stroke_limit: float = _spec("float", default=0.45, check=positive, doc="m, |lm| max")
    feedback_timeout_cycles: int = _spec("int", default=50, check=positive,
                                         doc="cycles without a node's FB before e-stop (= the watchdog at 1 kHz)")
    e2e_error_limit: int = _spec("int", default=20, check=positive,
                                 doc="frames failing E2E checks within e2e_error_window before e-stop")
    e2e_error_window: int = _spec("int", default=1000, check=positive, doc="cycles")
    deadline_miss_limit: int = _spec("int", default=20, check=positive,
                                     doc="misses within deadline_miss_window before e-stop")
    deadline_miss_window: int = _spec("int", default=1000, check=positive, doc="cycles")
    deadline_factor: float = _spec("float", default=3.0, check=positive, doc="late if period > factor·T")
    sigma_lm: float = _spec("float", default=2e-6, check=positive, doc="m, encoder noise for the KF")
    sigma_delta: float = _spec("float", default=2e-5, check=positive, doc="m, spring sensor noise for the KF")
    process_accel: float = _spec("float", default=5.0, check=positive, doc="m/s^2, KF process noise")
    estimator: str = _spec("str", default="compiled", choices=("compiled", "filterpy"),
                           doc="EKF backend: one numba kernel per cycle, or filterpy (the reference)")
    realtime: bool = _spec("bool", default=False, doc="try SCHED_FIFO + mlockall")
    cpu: int | None = _spec("int", default=None, check=non_negative, doc="pin the loop to this CPU")
    wait_policy: str = _spec("str", default="fifo", choices=("fifo", "other"),
                             doc="with realtime: wait for the deadline at SCHED_FIFO, or drop to SCHED_OTHER "
                                 "for the wait (spins then escape the kernel's RT throttling; docs/realtime.md)")
    cpu_dma_latency: int | None = _spec(
        "int", default=None, check=non_negative,
        doc="µs, hold the kernel's CPU wake-up latency request (/dev/cpu_dma_latency) during the run; "
            "0: idle CPUs poll instead of halting (docs/realtime.md)")
    cable_stiffness: float = _spec("float", default=0.0, check=non_negative,
                                   doc="N/m, EA/L of one cable segment for the estimator (0: rigid)")
    carriage_friction: PerActuator = _spec(
        "per_actuator", default=0.0, check=each(non_negative),
        doc="N, the Coulomb friction of each carriage the controller compensates (feedforward at the plan's "
            "carriage speeds, and in the estimator's model; [sim] carriage_friction is the simulated plant's; "
            "a list: per actuator); cableloop identify measures it")
    carriage_viscous: PerActuator = _spec(
        "per_actuator", default=0.0, check=each(non_negative),
        doc="N·s/m, the viscous friction of each carriage the controller compensates (a list: per actuator)")
    encoder_offset: PerActuator = _spec(
        "per_actuator", default=0.0,
        doc="m, what each node's encoder reads at the reference pose (subtracted from lm before use)")
    deflection_offset: PerActuator = _spec(
        "per_actuator", default=0.0,
        doc="m, what each node's spring sensor reads at zero deflection (subtracted from δ); cableloop "
            "identify measures it")
    deflection_gain: PerActuator = _spec(
        "per_actuator", default=1.0, check=each(positive),
        doc="each spring sensor's reading per metre of deflection (δ = (reading - offset) / gain); cableloop "
            "identify measures it")
    disturbance_bandwidth: float = _spec("float", default=30.0, check=non_negative,
                                         doc="rad/s, bandwidth of the estimator's disturbance estimate (the "
                                             "acceleration the model leaves unexplained, cancelled by the law; "
                                             "0: off)")
    correction_slew: float = _spec("float", default=2000.0, check=slew_rate,
                                   doc="N/s, the most the law's feedback correction (kp e + kd ė - b̂ through Eq. "
                                       "11) may change on any actuator, per second: a jump of the estimate (a "
                                       "stall, late feedback) is corrected over a few cycles, not in one step "
                                       "that rings the cable mode (0: no limit)")
    cable_notch_width: float = _spec("float", default=1.0, check=notch_width,
                                     doc="relative -3 dB width (1/Q) of the notch on the feedback correction at "
                                         "the cable mode (from cable_stiffness): no feedback gain at that lightly "
                                         "damped mode, which a sensor reporting late would otherwise drive (0: off)")
    guard_cycles: int = _spec("int", default=3, check=positive, doc="cycles below the margin before the guard acts")
    tracking_limit: float = _spec("float", default=0.02, check=positive,
                                  doc="m, |estimate - plan| beyond this for tracking_cycles cycles: e-stop")
    tracking_cycles: int = _spec("int", default=5, check=positive, doc="cycles beyond tracking_limit before e-stop")
    innovation_gate: float = _spec("float", default=150.0, check=positive,
                                   doc="chi-square (2 dof) bound on one node's [lm, δ] innovation: above it the "
                                       "reading is not fused (a fault bound, not a noise one: sample-timing "
                                       "jitter on a loaded host reaches d² 75; the faults it catches, 175-10⁶)")
    innovation_cycles: int = _spec("int", default=5, check=positive,
                                   doc="cycles in a row a node fails the innovation gate before e-stop")
    guard_decel: float = _spec("float", default=2.0, check=positive, doc="1/s, tension guard slow-down rate")
    guard_ramp: float = _spec("float", default=0.05, check=positive,
                              doc="s, the slow-down builds up and fades over this time (no step in acceleration)")
    enable_timeout: float = _spec("float", default=2.0, check=positive, doc="s, wait for nodes READY/ENABLED")
    hold_after: float = _spec("float", default=0.1, check=non_negative, doc="s, hold at the end before disable")

    @property
    def period(self) -> float:
        """s, the control period T = 1 / rate."""
        return 1.0 / self.rate


@dataclass(frozen=True)
class SimSection:
    """HIL plant: elastic cables, carriages, moving pulleys, sensors, faults."""

    physics_rate: float = _spec("float", default=10_000.0, check=positive, doc="Hz")
    cable_ea: float = _spec("float", default=2.0e4, check=positive, doc="N, axial stiffness EA")
    cable_mode_damping: float = _spec(
        "float", default=0.03, check=non_negative,
        doc="damping ratio of the end-effector-on-cable mode (the slowest mode that stretches the cables): "
            "Kelvin-Voigt cables, T = EA (ε + τ ε̇), τ = 2ζ/ω of that mode (docs/hil.md, Cable damping)")
    cable_damping: float | None = _spec(
        "float", default=None, check=non_negative,
        doc="instead of cable_mode_damping: the damping ratio of one segment against the pulley mass")
    pulley_mass: float = _spec("float", default=0.01, check=positive, doc="kg, moving pulleys + spring end")
    carriage_friction: PerActuator = _spec("per_actuator", default=0.0, check=each(non_negative),
                                           doc="N, Coulomb friction of a carriage in motion (a list: per carriage)")
    carriage_breakaway: PerActuator | None = _spec(
        "per_actuator", default=None, check=each(non_negative),
        doc="N, static friction at rest (Stribeck: falls to carriage_friction over stribeck_speed; unset: "
            "carriage_friction)")
    stribeck_speed: float = _spec("float", default=0.01, check=positive,
                                  doc="m/s, speed over which friction falls from breakaway to Coulomb")
    carriage_viscous: PerActuator = _spec("per_actuator", default=0.0, check=each(non_negative),
                                          doc="N·s/m (a list: per carriage)")
    pulley_error_a: tuple[tuple[float, ...], ...] | None = _spec(
        "points", default=None, doc="m, where each pulley A_i really is, relative to [mechanism]'s (per loop)")
    pulley_error_b: tuple[tuple[float, ...], ...] | None = _spec(
        "points", default=None, doc="m, the same for the pulleys B_i")
    encoder_offset: PerActuator = _spec("per_actuator", default=0.0,
                                        doc="m, each node's encoder reading at the reference pose")
    deflection_offset: PerActuator = _spec("per_actuator", default=0.0,
                                           doc="m, each spring sensor's reading at zero deflection")
    deflection_gain: PerActuator = _spec("per_actuator", default=1.0, check=each(positive),
                                         doc="each spring sensor's reading per metre of deflection")
    force_max: float = _spec("float", default=150.0, check=positive, doc="N, actuator saturation")
    stroke: float = _spec("float", default=0.45, check=positive, doc="m, |lm| hard limit")
    gravity: tuple[float, ...] | None = _spec("floats", default=None, doc="m/s^2 vector")
    encoder_resolution: float = _spec("float", default=1e-6, check=positive, doc="m")
    noise_lm: float = _spec("float", default=1e-6, check=non_negative, doc="m (1σ)")
    noise_delta: float = _spec("float", default=1e-5, check=non_negative, doc="m (1σ)")
    latency_cycles: int = _spec("int", default=0, check=non_negative, doc="sensor readings this many SYNCs old")
    seed: int = _spec("int", default=1, doc="sensor noise seed")
    faults: tuple[str, ...] = _spec("strs", default=(), doc="injected faults, as --fault (docs/hil.md)")
    node_impl: str = _spec("str", default="python", choices=("python", "c"),
                           doc="the virtual nodes' protocol logic: python (firmware_iface/node.py) or c "
                               "(firmware_iface/c/cl_node.c, the firmware's own code, built with the C compiler "
                               "on first use)")


def _endpoint(v: tuple[str, ...]) -> str | None:
    for e in v:
        proto, _, rest = e.partition("/")
        if proto not in ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream") or not rest:
            return f"expected zenoh endpoints like tcp/127.0.0.1:7447, got {e!r}"
    return None


def _robot_name(v: str) -> str | None:
    ok = v and all(c.isalnum() or c in "-_." for c in v)
    return None if ok else "expected a key-safe name (letters, digits, - _ .)"


@dataclass(frozen=True)
class TelemetrySection:
    """zenoh telemetry (see telemetry/schema.py for the key space)."""

    enabled: bool = _spec("bool", default=False, doc="publish telemetry over zenoh")
    robot: str = _spec("str", default="robot1", check=_robot_name, doc="the <robot> part of every key")
    mode: str = _spec("str", default="peer", choices=("peer", "client"),
                      doc="zenoh session mode (client: through a router)")
    listen: tuple[str, ...] = _spec("strs", default=(), check=_endpoint, doc="zenoh endpoints to listen on")
    connect: tuple[str, ...] = _spec("strs", default=(), check=_endpoint,
                                     doc="zenoh endpoints to connect to (a router, a peer)")
    multicast_scouting: bool = _spec("bool", default=False, doc="zenoh multicast scouting (off: explicit endpoints)")
    zenoh_config: str | None = _spec(
        "str", default=None,
        doc="a zenoh JSON5 config file (TLS certificates, user/password, access control) under the keys above: "
            "mode and scouting from here, listen/connect only where given (docs/telemetry.md, Lab network)")
    state_rate: float = _spec("float", default=100.0, check=positive, doc="Hz, state/cables/actuators")
    timing_rate: float = _spec("float", default=10.0, check=positive, doc="Hz, loop timing")
    queue: int = _spec("int", default=2048, check=positive, doc="samples buffered before the oldest are dropped")


@dataclass(frozen=True)
class Config:
    mechanism: MechanismSection
    spring: SpringSection
    can: CanSection
    control: ControlSection
    sim: SimSection
    telemetry: TelemetrySection = TelemetrySection()
    source: str = "<memory>"


_SECTIONS: dict[str, tuple[type, bool]] = {
    "mechanism": (MechanismSection, True),
    "spring": (SpringSection, True),
    "can": (CanSection, False),
    "control": (ControlSection, False),
    "sim": (SimSection, False),
    "telemetry": (TelemetrySection, False),
}

_TYPE_NAMES = {
    "float": "a number",
    "int": "an integer",
    "bool": "true or false",
    "str": "a string",
    "points": "a list of coordinate lists, e.g. [[x, y], ...]",
    "ints": "a list of integers",
    "floats": "a list of numbers",
    "per_actuator": "a number or a list of numbers (one per actuator)",
    "strs": "a list of strings",
}


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _coerce(kind: str, v: Any) -> Any:
    """Return the typed value, or raise TypeError (message filled in by caller)."""
    if kind == "float":
        if not _is_num(v) or not math.isfinite(float(v)):
            raise TypeError
        return float(v)
    if kind == "int":
        if not isinstance(v, int) or isinstance(v, bool):
            raise TypeError
        return v
    if kind == "bool":
        if not isinstance(v, bool):
            raise TypeError
        return v
    if kind == "str":
        if not isinstance(v, str):
            raise TypeError
        return v
    if kind == "points":
        if not isinstance(v, list) or not all(
            isinstance(p, list) and p and all(_is_num(c) and math.isfinite(c) for c in p) for p in v
        ):
            raise TypeError
        return tuple(tuple(float(c) for c in p) for p in v)
    if kind == "floats":
        if not isinstance(v, list) or not all(_is_num(c) and math.isfinite(c) for c in v):
            raise TypeError
        return tuple(float(c) for c in v)
    if kind == "per_actuator":
        if _is_num(v) and math.isfinite(float(v)):
            return float(v)
        if not isinstance(v, list) or not v or not all(_is_num(c) and math.isfinite(c) for c in v):
            raise TypeError
        return tuple(float(c) for c in v)
    if kind == "ints":
        if not isinstance(v, list) or not all(isinstance(c, int) and not isinstance(c, bool) for c in v):
            raise TypeError
        return tuple(v)
    if kind == "strs":
        if not isinstance(v, list) or not all(isinstance(c, str) for c in v):
            raise TypeError
        return tuple(v)
    raise AssertionError(kind)


def _section(name: str, cls: type, table: Any) -> Any:
    if not isinstance(table, dict):
        raise ConfigError(f"[{name}]: expected a table, got {type(table).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise ConfigError(
            f"{name}.{unknown[0]}: unknown key (expected one of: {', '.join(fields)})"
        )
    values: dict[str, Any] = {}
    for fname, f in fields.items():
        meta = f.metadata
        key = f"{name}.{fname}"
        if fname not in table:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{key}: missing (expected {_TYPE_NAMES[meta['kind']]}"
                                  + (f", {meta['doc']}" if meta["doc"] else "") + ")")
            continue
        raw = table[fname]
        try:
            v = _coerce(meta["kind"], raw)
        except TypeError:
            raise ConfigError(
                f"{key}: expected {_TYPE_NAMES[meta['kind']]}, got {raw!r}"
            ) from None
        if meta["choices"] and v not in meta["choices"]:
            raise ConfigError(f"{key}: expected one of {list(meta['choices'])}, got {v!r}")
        if meta["check"]:
            msg = meta["check"](v)
            if msg:
                raise ConfigError(f"{key}: {msg}, got {raw!r}" + (f" ({meta['doc']})" if meta["doc"] else ""))
        values[fname] = v
    return cls(**values)


def parse_config(data: dict[str, Any], source: str = "<memory>") -> Config:
    """Validate a parsed TOML document; raises :class:`ConfigError`."""
    unknown = sorted(set(data) - set(_SECTIONS))
    if unknown:
        raise ConfigError(f"[{unknown[0]}]: unknown section (expected: {', '.join(_SECTIONS)})")
    sections: dict[str, Any] = {}
    for name, (cls, required) in _SECTIONS.items():
        if name not in data:
            if required:
                raise ConfigError(f"[{name}]: missing section")
            data_t: dict[str, Any] = {}
        else:
            data_t = data[name]
        sections[name] = _section(name, cls, data_t)
    cfg = Config(source=source, **sections)
    _cross_checks(cfg)
    return cfg


def actuator_count(kind: str) -> int:
    """Actuators (= loops = DOF) of a mechanism kind."""
    return 2 if kind == "planar" else 3


def per_actuator(v: PerActuator | None, n: int, default: float = 0.0) -> tuple[float, ...]:
    """A per-actuator value as ``n`` numbers."""
    if v is None:
        return (default,) * n
    return v if isinstance(v, tuple) else (v,) * n


def _list_lengths(cfg: Config) -> None:
    n = actuator_count(cfg.mechanism.kind)
    for sec in ("mechanism", "spring", "control", "sim"):
        table = getattr(cfg, sec)
        for f in dataclasses.fields(table):
            v = getattr(table, f.name)
            if f.metadata["kind"] == "per_actuator" and isinstance(v, tuple) and len(v) != n:
                raise ConfigError(f"{sec}.{f.name}: expected one number or {n} (one per actuator of a "
                                  f"{cfg.mechanism.kind} mechanism), got {len(v)}: {list(v)}")
    for key in ("pulley_error_a", "pulley_error_b"):
        pts = getattr(cfg.sim, key)
        if pts is not None and (len(pts) != n or any(len(p) != n for p in pts)):
            raise ConfigError(f"sim.{key}: expected {n} points of {n} coordinates for a {cfg.mechanism.kind} "
                              f"mechanism, got {[list(p) for p in pts]}")


def _cross_checks(cfg: Config) -> None:
    """Checks across keys that need no model (the composition root checks the rest)."""
    _list_lengths(cfg)
    if cfg.can.interface not in (None, "virtual", "socketcan", "udp_multicast"):
        # Other python-can interfaces are accepted but named so a typo is visible.
        import can

        if cfg.can.interface not in can.VALID_INTERFACES:
            raise ConfigError(
                f"can.interface: unknown python-can interface {cfg.can.interface!r} "
                f"(expected one of {sorted(can.VALID_INTERFACES)})"
            )
    dt_phys = 1.0 / cfg.sim.physics_rate
    dt_ctrl = cfg.control.period
    if dt_phys > dt_ctrl:
        raise ConfigError(
            f"sim.physics_rate: physics step {dt_phys:g} s is larger than the control period "
            f"{dt_ctrl:g} s (expected physics_rate >= control.rate = {cfg.control.rate:g} Hz)"
        )


CONFIG_MAX_BYTES = 1 << 20
"""a config or plant file larger than this is refused unread (no config is near it)"""


def read_toml(path: str | Path, what: str = "config") -> dict[str, Any]:
    """A TOML file as a dict; ConfigError (never a traceback) if it is missing, huge, binary,
    not UTF-8 or not TOML."""
    p = Path(path)
    text = read_text(p, label=str(p), kind=what, form="a UTF-8 TOML file", limit=CONFIG_MAX_BYTES)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{p}: invalid TOML ({e})") from None


def load_config(path: str | Path) -> Config:
    """Read and validate a TOML config file; raises :class:`ConfigError`."""
    p = Path(path)
    data = read_toml(p)
    try:
        return parse_config(data, source=str(p))
    except ConfigError as e:
        raise ConfigError(f"{p}: {e}") from None


PLANT_SECTIONS = ("mechanism", "spring", "sim")
"""the sections a plant file may override (what the hardware is, not how it is controlled)"""


def _toml_value(v: Any) -> Any:
    return [_toml_value(x) for x in v] if isinstance(v, tuple) else v


def plant_config(cfg: Config, path: str | Path) -> Config:
    """``cfg`` with the ``[mechanism]``, ``[spring]`` and ``[sim]`` keys of the plant file at
    ``path`` overriding its own: the simulated hardware, while the controller keeps ``cfg``.
    Every key is validated as in a config; ConfigError names the file and the key."""
    p = Path(path)
    return apply_plant(cfg, read_toml(p, "plant file"), str(p))


def apply_plant(cfg: Config, data: dict[str, Any], label: str) -> Config:
    """``cfg`` with the plant tables ``data`` (as a plant file holds them) overriding its own; errors
    start with ``label`` (the file, or what drew the values)."""
    p = label
    other = sorted(set(data) - set(PLANT_SECTIONS))
    if other:
        raise ConfigError(f"{p}: [{other[0]}]: a plant file overrides only {', '.join(PLANT_SECTIONS)} "
                          "(the controller's settings stay in the config)")
    changes: dict[str, Any] = {}
    for name in PLANT_SECTIONS:
        if name not in data:
            continue
        cls = _SECTIONS[name][0]
        base = {k: _toml_value(v) for k, v in dataclasses.asdict(getattr(cfg, name)).items() if v is not None}
        if not isinstance(data[name], dict):
            raise ConfigError(f"{p}: [{name}]: expected a table, got {type(data[name]).__name__}")
        try:
            changes[name] = _section(name, cls, {**base, **data[name]})
        except ConfigError as e:
            raise ConfigError(f"{p}: {e}") from None
    plant = dataclasses.replace(cfg, source=f"{cfg.source} + plant {p}", **changes)
    try:
        _cross_checks(plant)
    except ConfigError as e:
        raise ConfigError(f"{p}: {e}") from None
    return plant
