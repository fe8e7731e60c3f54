"""The composition root: a validated :class:`Config` turned into the parts of a rig.

Everything that needs more than one section, or the model, is derived here once
(the :class:`Mechanism`, the control period ``T = 1/rate``, the node id of each
actuator, the parsed faults) and handed to the components, which take only the
sections and objects they use.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cableloop.config import Config, load_config, plant_config
from cableloop.errors import ConfigError
from cableloop.hil_sim.faults import FaultSpec, parse_faults
from cableloop.mechanism.geometry import Mechanism

if TYPE_CHECKING:
    import can

    from cableloop.config import TelemetrySection
    from cableloop.controller.loop import Controller
    from cableloop.controller.trajectory import Trajectory
    from cableloop.firmware_iface.bus import Link
    from cableloop.firmware_iface.master import BusMaster
    from cableloop.hil_sim.sim import Simulator
    from cableloop.telemetry.publisher import Telemetry

__all__ = ["Rig", "build", "with_plant", "plant_mechanism", "load", "controller", "simulator", "master", "telemetry",
           "open_telemetry", "observe", "config_dict"]


@dataclass(frozen=True)
class Rig:
    """A config and what follows from it, derived once."""

    cfg: Config
    mech: Mechanism
    period: float
    """s, the control period T = 1 / [control] rate."""
    node_ids: tuple[int, ...]
    """Node id of actuator i (``[can] node_ids``, or 1..n)."""
    faults: tuple[FaultSpec, ...]
    """``[sim] faults``, parsed."""
    plant: Config | None = None
    """the simulated hardware where it differs from ``cfg`` (``--plant``); None: the plant is the model"""

    @property
    def plant_cfg(self) -> Config:
        """The config the simulated plant is built from (``cfg`` unless a plant file overrides it)."""
        return self.cfg if self.plant is None else self.plant

    @property
    def plant_mech(self) -> Mechanism:
        """The simulated plant's mechanism (the controller's ``mech`` unless ``--plant``), its pulleys
        where ``[sim] pulley_error_a/_b`` mount them."""
        return plant_mechanism(self)


def _plant_mech(plant: Config, mech: Mechanism) -> Mechanism:
    pm = Mechanism.from_sections(plant.mechanism, plant.spring)
    if (pm.kind, pm.n) != (mech.kind, mech.n):
        raise ConfigError(f"mechanism.kind: the plant is {pm.kind}, the controller's config {mech.kind}")
    return pm


def plant_mechanism(rig: Rig) -> Mechanism:
    """:attr:`Rig.plant_mech`; ConfigError where the plant's sections or its pulleys as mounted
    are not a mechanism of the controller's kind enclosing the reference."""
    from cableloop.hil_sim.hardware import with_pulley_errors

    base = rig.mech if rig.plant is None else _plant_mech(rig.plant, rig.mech)
    return with_pulley_errors(base, rig.plant_cfg.sim)


def build(cfg: Config, plant: str | Path | None = None) -> Rig:
    """The rig of ``cfg`` (and of the plant file ``plant``: the simulated hardware's
    ``[mechanism]``, ``[spring]``, ``[sim]`` where they differ); ConfigError naming the key
    where sections disagree."""
    mech = Mechanism.from_sections(cfg.mechanism, cfg.spring)
    n, d = mech.n, mech.d
    ids = cfg.can.node_ids
    if ids is not None:
        if len(ids) != n:
            raise ConfigError(f"can.node_ids: expected {n} ids for a {cfg.mechanism.kind} mechanism, got {list(ids)}")
        if len(set(ids)) != n or not all(1 <= i <= 3 for i in ids):
            raise ConfigError(f"can.node_ids: expected distinct ids in 1..3, got {list(ids)}")
    if cfg.sim.gravity is not None and len(cfg.sim.gravity) != d:
        raise ConfigError(f"sim.gravity: expected a {d}-vector for a {cfg.mechanism.kind} mechanism")
    _safety_bounds(cfg)
    _notch_band(cfg, mech)
    faults = parse_faults(cfg.sim.faults)
    check_faults(faults, n)
    rig = Rig(cfg, mech, cfg.control.period, tuple(ids) if ids else tuple(range(1, n + 1)), faults)
    if plant is None:
        plant_mechanism(rig)  # the pulleys as mounted must still enclose the reference
    return rig if plant is None else with_plant(rig, plant_config(cfg, plant), str(plant))


def with_plant(rig: Rig, plant: Config, label: str) -> Rig:
    """``rig`` driving the simulated hardware ``plant`` (a config from :func:`plant_config` or
    :func:`apply_plant`); ConfigError starting with ``label`` where it cannot be that robot."""
    d = rig.mech.d
    try:
        plant_mechanism(dataclasses.replace(rig, plant=plant))
    except ConfigError as e:
        raise ConfigError(f"{label}: {e}") from None
    if plant.sim.gravity is not None and len(plant.sim.gravity) != d:
        raise ConfigError(f"{label}: sim.gravity: expected a {d}-vector for a {rig.cfg.mechanism.kind} mechanism")
    faults = parse_faults(plant.sim.faults)
    check_faults(faults, rig.mech.n)
    return dataclasses.replace(rig, faults=faults, plant=plant)


COMMAND_TIMEOUT_MAX = 0.2
"""s: the longest node watchdog accepted (a dead controller's last command acts this long)"""
HEARTBEAT_TIMEOUT_MAX = 1.0
"""s: the longest a silent node may go unnoticed"""


def _safety_bounds(cfg: Config) -> None:
    """The safety settings within what the wire and the hardware allow (ConfigError names the key)."""
    from cableloop.firmware_iface.frames import signal_range

    can_, c = cfg.can, cfg.control
    if can_.command_timeout > COMMAND_TIMEOUT_MAX:
        raise ConfigError(f"can.command_timeout: {can_.command_timeout:g} s is longer than {COMMAND_TIMEOUT_MAX:g} s: "
                          "after a controller failure the nodes would keep its last force that long")
    if can_.heartbeat_timeout > HEARTBEAT_TIMEOUT_MAX:
        raise ConfigError(f"can.heartbeat_timeout: {can_.heartbeat_timeout:g} s is longer than "
                          f"{HEARTBEAT_TIMEOUT_MAX:g} s")
    if can_.heartbeat_timeout <= can_.status_period:
        raise ConfigError(f"can.heartbeat_timeout: {can_.heartbeat_timeout:g} s must exceed can.status_period "
                          f"{can_.status_period:g} s (every heartbeat would be stale)")
    f_lo, f_hi = signal_range("CMD", "Force1")
    if c.force_limit > f_hi:
        raise ConfigError(f"control.force_limit: {c.force_limit:g} N is beyond what CMD can carry "
                          f"([{f_lo:g}, {f_hi:g}] N)")
    l_lo, l_hi = signal_range("FB1", "Position")
    if c.stroke_limit >= l_hi:
        raise ConfigError(f"control.stroke_limit: {c.stroke_limit:g} m must lie inside what FB can report "
                          f"(|lm| < {l_hi:g} m)")
    if not c.tension_margin > 0:
        raise ConfigError(f"control.tension_margin: expected a positive cable force (N), got {c.tension_margin:g}: "
                          "with 0 a plan may command slack cables")


def _notch_band(cfg: Config, mech: Mechanism) -> None:
    """The notch at the cable mode a controller of ``cfg`` would build (ConfigError where its band
    reaches beyond the Nyquist frequency: :func:`controller.shaping.cable_notch`)."""
    from cableloop.controller.shaping import cable_notch
    from cableloop.mechanism.cable_mode import cable_mode

    c = cfg.control
    cable_notch(cable_mode(mech, c.cable_stiffness), c.period, c.cable_notch_width)


def with_node_impl(rig: Rig, impl: str | None) -> Rig:
    """``rig`` whose simulated nodes run ``impl`` (``--node-impl``; None: as configured)."""
    if impl is None:
        return rig

    def sim_of(c: Config) -> Config:
        return dataclasses.replace(c, sim=dataclasses.replace(c.sim, node_impl=impl))

    return dataclasses.replace(rig, cfg=sim_of(rig.cfg), plant=None if rig.plant is None else sim_of(rig.plant))


def check_faults(faults: tuple[FaultSpec, ...], n: int) -> None:
    """Faults that name an actuator (``node``, 1..n) or a cable the robot has (ConfigError naming it)."""
    cables = {f"{side}{i}" for side in "ab" for i in range(1, n + 1)}
    for f in faults:
        if "node" in f.params and not 1 <= int(float(f["node"])) <= n:
            raise ConfigError(f"sim.faults: {f.name}: node {f['node']:g} is not one of this robot's {n} actuators "
                              f"(1..{n})")
        if "cable" in f.params and str(f["cable"]) not in cables:
            raise ConfigError(f"sim.faults: {f.name}: cable {f['cable']!r} is not one of this robot's cables "
                              f"{sorted(cables)}")


def load(path: str | Path, plant: str | Path | None = None) -> Rig:
    """Read, validate and build a config file (and a plant file); ConfigError (exit 2) names the
    file and key."""
    cfg = load_config(path)
    try:
        return build(cfg, plant)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


def controller(rig: Rig, master: BusMaster, traj: Trajectory, **kw: Any) -> Controller:
    """The :class:`Controller` of ``rig`` on ``master`` (``clock``, ``on_event`` pass through)."""
    from cableloop.controller.loop import Controller

    c = rig.cfg
    return Controller(master, traj, mech=rig.mech, control=c.control, period=rig.period,
                      command_timeout=c.can.command_timeout, **kw)


def simulator(rig: Rig, bus: can.BusABC, *, extra_faults: tuple[str, ...] = (), **kw: Any) -> Simulator:
    """The :class:`Simulator` of ``rig`` on ``bus`` with ``[sim] faults`` plus ``extra_faults``."""
    from cableloop.hil_sim.sim import Simulator

    c = rig.cfg
    extra = parse_faults(extra_faults)
    check_faults(extra, rig.mech.n)
    return Simulator(bus, mech=rig.plant_mech, sim=rig.plant_cfg.sim, period=rig.period, node_ids=rig.node_ids,
                     faults=rig.faults + extra, command_timeout=c.can.command_timeout,
                     status_period=c.can.status_period, safe_decel=c.can.safe_decel,
                     safe_ramp=c.can.safe_ramp, **kw)


def master(rig: Rig, bus: can.BusABC, link: Link, clock: Callable[[], float]) -> BusMaster:
    """The protocol master of ``rig``'s nodes on ``bus`` (``link``: what the opened bus can do)."""
    from cableloop.firmware_iface.master import BusMaster

    return BusMaster(bus, list(rig.node_ids), rig.cfg.can.heartbeat_timeout, clock=clock, echoes=link.echoes,
                     kernel_filters=link.kernel_filters, fd=link.fd)


def open_telemetry(rig: Rig, sec: TelemetrySection | None, role: str,
                   stack: contextlib.ExitStack) -> Telemetry | None:
    """Started telemetry when ``sec`` enables it (closed with ``stack``), else None."""
    if sec is None or not sec.enabled:
        return None
    tel = telemetry(rig, sec, role=role)
    tel.start()
    stack.callback(tel.close)
    return tel


def config_dict(cfg: Config) -> dict[str, Any]:
    """The config as plain data, section by section (the ``config`` queryable's payload)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        out[f.name] = dataclasses.asdict(v) if dataclasses.is_dataclass(v) and not isinstance(v, type) else v
    return out


def telemetry(rig: Rig, sec: TelemetrySection, role: str = "controller", rate: float | None = None) -> Telemetry:
    """The :class:`Telemetry` publisher of ``rig`` (``rate``: samples offered per second)."""
    from cableloop.telemetry.publisher import Telemetry

    c = rig.cfg
    return Telemetry(sec, role=role, rate=rate or c.control.rate, node_ids=rig.node_ids,
                     tension_margin=c.control.tension_margin, heartbeat_timeout=c.can.heartbeat_timeout,
                     config=config_dict(c))


def observe(ctrl: Controller, tel: Telemetry) -> None:
    """Telemetry watches the controller's cycle snapshots at its own rates."""
    ctrl.observe(tel.on_cycle, every=tel.every_state)
    ctrl.observe(tel.on_timing, every=tel.every_timing, timing=True)
