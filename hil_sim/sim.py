"""The HIL simulator: the plant behind virtual actuator nodes on any CAN bus.

Each node runs ``firmware_iface.node.NodeLogic`` unchanged (protocol, state
machine, watchdog, e-stop), with the sensors and faults of ``[sim]``.

Modes:
- **lockstep**: each valid CMD first advances the physics by one control
  period with the previous setpoints, then is applied, then the nodes sample
  and answer. Deterministic and faster than real time. If no CMD arrives for
  the watchdog time of wall clock, simulated time follows the wall clock
  (so a dead controller still trips the node watchdogs).
- **realtime**: physics follows the wall clock; CMDs are applied as they arrive.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Callable

import can
import numpy as np

from cableloop.config import Config
from firmware_iface.codec import CMD_ID
from firmware_iface.node import NodeLogic
from firmware_iface.states import Fault, State
from hil_sim.faults import FaultSpec, parse_faults
from hil_sim.plant import Plant, PlantParams, Truth
from mechanism.geometry import Mechanism

__all__ = ["Simulator", "SimStats"]

log = logging.getLogger(__name__)


@dataclass
class SimStats:
    cmds: int = 0
    frames_in: int = 0
    frames_out: int = 0
    dropped: int = 0
    corrupted: int = 0
    delayed: int = 0
    node_faults: dict[int, str] = field(default_factory=dict)


class Simulator:
    """Plant + virtual nodes on ``bus`` (not owned). Call :meth:`step` in your own
    loop (tests) or :meth:`run` (the ``cableloop sim`` process)."""

    def __init__(self, cfg: Config, bus: can.BusABC, mode: str = "lockstep",
                 extra_faults: tuple[str, ...] = (), clock: Callable[[], float] = time.monotonic,
                 on_truth: Callable[[Truth], None] | None = None) -> None:
        self.cfg, self.bus, self.mode, self.clock = cfg, bus, mode, clock
        self.mech = Mechanism.from_config(cfg)
        s = cfg.sim
        self.plant = Plant(self.mech, PlantParams(s.cable_ea, s.cable_damping, s.pulley_mass,
                                                  s.carriage_friction, s.carriage_viscous, s.force_max,
                                                  s.stroke, 1.0 / s.physics_rate),
                           gravity=None if s.gravity is None else np.array(s.gravity))
        self.faults: tuple[FaultSpec, ...] = parse_faults(tuple(s.faults) + tuple(extra_faults))
        self.node_ids = list(cfg.can.node_ids or range(1, self.mech.n + 1))
        self.nodes = [NodeLogic(i, command_timeout=cfg.can.command_timeout, status_period=cfg.can.status_period)
                      for i in self.node_ids]
        for n in self.nodes:
            n.boot()
        self.period = 1.0 / cfg.control.rate
        self.rng = np.random.default_rng(s.seed)
        self.stats = SimStats()
        self.on_truth = on_truth
        self._history: list[tuple[np.ndarray, np.ndarray]] = []
        self._frozen: dict[tuple[int, str], float] = {}
        self._delayed: list[tuple[float, can.Message]] = []
        self._last_cmd_wall = clock()
        self._idle_wall = 0.0
        self._wall0 = clock()
        self._sim0 = 0.0
        for f in self.faults:
            if f.name == "saturate":
                self.plant.force_max[int(f["node"]) - 1] = float(f["force"])

    # ----------------------------------------------------------------- faults
    def _active(self, name: str) -> list[FaultSpec]:
        return [f for f in self.faults if f.name == name and self.plant.t >= float(f.params.get("at", 0.0))]

    def _rate(self, name: str) -> float:
        return max((float(f["rate"]) for f in self.faults if f.name == name), default=0.0)

    def _send(self, msg: can.Message, node: int) -> None:
        if any(int(f["node"]) == node for f in self._active("silent")):
            return
        if self.rng.random() < self._rate("drop"):
            self.stats.dropped += 1
            return
        if self.rng.random() < self._rate("corrupt"):
            self._flip(msg)
        if self.rng.random() < self._rate("delay"):
            by = max(float(f["by"]) for f in self.faults if f.name == "delay")
            self.stats.delayed += 1
            self._delayed.append((self.clock() + by, msg))
            return
        self.bus.send(msg)
        self.stats.frames_out += 1

    def _flip(self, msg: can.Message) -> None:
        bit = int(self.rng.integers(8 * len(msg.data)))
        msg.data[bit // 8] ^= 1 << (bit % 8)
        self.stats.corrupted += 1

    # ---------------------------------------------------------------- sensors
    def _sensors(self) -> tuple[np.ndarray, np.ndarray]:
        """Encoder lm (quantised, noisy) and spring deflection δ (noisy), with latency."""
        s = self.cfg.sim
        lm = self.plant.x.copy()
        de = self.plant.h.copy()
        self._history.append((lm, de))
        lag = s.latency_cycles
        if len(self._history) > lag + 1:
            self._history.pop(0)
        lm, de = self._history[0]
        lm = np.round((lm + self.rng.normal(0, s.noise_lm, lm.shape)) / s.encoder_resolution) * s.encoder_resolution
        de = de + self.rng.normal(0, s.noise_delta, de.shape)
        for f in self._active("jump"):
            i = int(f["node"]) - 1
            (lm if f["sensor"] == "lm" else de)[i] += float(f["size"])
        for f in self._active("freeze"):
            i, which = int(f["node"]) - 1, str(f["sensor"])
            arr = lm if which == "lm" else de
            arr[i] = self._frozen.setdefault((i, which), float(arr[i]))
        return np.clip(lm, -0.5, 0.5), np.clip(de, -0.1, 0.13)

    # ------------------------------------------------------------------ core
    def _apply_plant_inputs(self) -> None:
        fm = np.array([n.force_setpoint for n in self.nodes])
        hold = np.array([0 if n.applies_force else 1 for n in self.nodes])
        self.plant.set_forces(fm, hold)
        for f in self._active("break"):
            c = str(f["cable"])
            k = (0 if c[0] == "a" else self.mech.n) + int(c[1]) - 1
            self.plant.broken[k] = 1

    def _local_faults(self) -> None:
        for i, n in enumerate(self.nodes):
            if n.state is State.FAULT:
                continue
            if abs(self.plant.x[i]) > self.cfg.sim.stroke:
                n.raise_fault(Fault.STROKE_LIMIT)
            elif n.applies_force and abs(n.force_setpoint) > self.plant.force_max[i] + 1e-9:
                n.raise_fault(Fault.OVER_FORCE)
            if n.state is State.FAULT:
                self.stats.node_faults[n.node] = n.fault.name

    def _advance_to(self, t_sim: float) -> None:
        dt = t_sim - self.plant.t
        if dt > 0:
            self.plant.advance(dt)

    def _handle(self, msg: can.Message) -> None:
        self.stats.frames_in += 1
        if self.rng.random() < self._rate("drop"):
            self.stats.dropped += 1
            return
        if self.rng.random() < self._rate("corrupt"):
            msg = can.Message(arbitration_id=msg.arbitration_id, data=bytearray(msg.data),
                              is_extended_id=msg.is_extended_id)
            self._flip(msg)
        is_cmd = msg.arbitration_id == CMD_ID
        if is_cmd and self.mode == "lockstep":
            self._advance_to(self.plant.t + self.period if self.stats.cmds else self.plant.t)
        now = self.plant.t if self.mode == "lockstep" else self.clock() - self._wall0
        sampled = [n.on_frame(msg, now) for n in self.nodes]
        if is_cmd:
            self._last_cmd_wall = self.clock()
            self.stats.cmds += int(any(sampled))
        if any(sampled):
            lm, de = self._sensors()
            for i, n in enumerate(self.nodes):
                if sampled[i]:
                    self._send(n.feedback(float(lm[i]), float(de[i])), n.node)
        self._housekeeping(now)

    def _housekeeping(self, now: float) -> None:
        for n in self.nodes:
            n.tick(now)
        self._local_faults()
        self._apply_plant_inputs()
        for i, n in enumerate(self.nodes):
            if n.status_due(now):
                self._send(n.status(now, float(np.clip(self.plant.fm[i] if n.applies_force else 0.0, -320, 320)),
                                    float(np.clip(self.plant.xd[i], -3.2, 3.2))), n.node)
        wall = self.clock()
        while self._delayed and self._delayed[0][0] <= wall:
            self.bus.send(self._delayed.pop(0)[1])
        if self.on_truth is not None:
            self.on_truth(self.plant.truth())

    def step(self, timeout: float = 0.0) -> bool:
        """Handle at most one frame (waiting up to ``timeout``); advance time when idle.
        Returns True if a frame was handled."""
        msg = self.bus.recv(timeout=timeout)
        if msg is not None:
            self._handle(msg)
            return True
        wall = self.clock()
        if self.mode == "realtime":
            self._advance_to(wall - self._wall0)
            self._housekeeping(self.plant.t)
        elif wall - self._last_cmd_wall > self.cfg.can.command_timeout:
            # Lockstep without SYNCs: simulated time follows the wall clock 1:1.
            last = max(self._last_cmd_wall + self.cfg.can.command_timeout, self._idle_wall)
            self._advance_to(self.plant.t + (wall - last))
            self._idle_wall = wall
            self._housekeeping(self.plant.t)
        return False

    def run(self, duration: float | None = None, stop: Callable[[], bool] = lambda: False) -> None:
        """Serve the bus until ``duration`` (s, wall clock) or ``stop()``."""
        end = None if duration is None else self.clock() + duration
        self._wall0 = self.clock()
        self._last_cmd_wall = self._wall0
        while not stop() and (end is None or self.clock() < end):
            self.step(timeout=0.0005 if self.mode == "realtime" else 0.002)

    def truth(self) -> Truth:
        return self.plant.truth()
