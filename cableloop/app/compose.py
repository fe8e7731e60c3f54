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

from cableloop.config import Config, load_config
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

__all__ = ["Rig", "build", "load", "controller", "simulator", "master", "telemetry", "open_telemetry", "observe",
           "config_dict"]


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


def build(cfg: Config) -> Rig:
    """The rig of ``cfg``; ConfigError naming the key where sections disagree."""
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
    faults = parse_faults(cfg.sim.faults)
    return Rig(cfg, mech, cfg.control.period, tuple(ids) if ids else tuple(range(1, n + 1)), faults)


def load(path: str | Path) -> Rig:
    """Read, validate and build a config file; ConfigError (exit 2) names the file and key."""
    cfg = load_config(path)
    try:
        return build(cfg)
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
    return Simulator(bus, mech=rig.mech, sim=c.sim, period=rig.period, node_ids=rig.node_ids,
                     faults=rig.faults + parse_faults(extra_faults), command_timeout=c.can.command_timeout,
                     status_period=c.can.status_period, **kw)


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
