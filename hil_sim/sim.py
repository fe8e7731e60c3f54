"""The HIL simulator: the plant behind virtual actuator nodes on any CAN bus.

Each node runs the firmware's protocol logic unchanged (state machine, watchdog,
e-stop): ``firmware_iface.node.NodeLogic`` or, with ``[sim] node_impl = "c"``, the C
``firmware_iface/c/cl_node.c`` itself; with the sensors and faults of ``[sim]``.

Modes:
- **lockstep**: each valid CMD first advances the physics by one control
  period with the previous setpoints, then is applied, then the nodes sample
  and answer. Deterministic and faster than real time. If no CMD arrives for
  the watchdog time of wall clock, simulated time follows the wall clock
  (so a dead controller still trips the node watchdogs).
- **realtime**: physics follows the wall clock; each frame is handled at its
  kernel RX instant (physics run up to it first), as RX-interrupt firmware would.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import can
import numpy as np

from cableloop.config import SimSection
from cableloop.firmware_iface.codec import CMD_ID, FrameError
from cableloop.firmware_iface.frames import parse, signal_range
from cableloop.firmware_iface.nodebank import make_bank
from cableloop.firmware_iface.states import Fault, State
from cableloop.hil_sim.faults import FaultSpec
from cableloop.hil_sim.hardware import plant_params
from cableloop.hil_sim.plant import Plant, Truth
from cableloop.hil_sim.sensors import Sensors
from cableloop.mechanism.geometry import Mechanism

__all__ = ["Simulator", "SimStats"]

log = logging.getLogger(__name__)

RX_HORIZON = 1.0  # s: a kernel RX timestamp older than this is not believed (the frame is "now")

# What STATUS can report: the wire's ranges.
FORCE_RANGE = signal_range("STATUS1", "Force")  # N
VELOCITY_RANGE = signal_range("STATUS1", "Velocity")  # m/s


@dataclass
class SimStats:
    cmds: int = 0
    frames_in: int = 0
    frames_out: int = 0
    dropped: int = 0
    corrupted: int = 0
    delayed: int = 0
    node_faults: dict[int, str] = field(default_factory=dict)
    answer_latency: deque[float] = field(default_factory=lambda: deque(maxlen=ANSWER_WINDOW))
    """s from each CMD's time stamp (the kernel's RX instant on SocketCAN) to the last of its FB
    frames handed to the bus, the last ``ANSWER_WINDOW`` CMDs (real time only): how late the
    simulated nodes answer, against the controller's feedback wait"""


ANSWER_WINDOW = 10_000


class Simulator:
    """Plant + virtual nodes on ``bus`` (not owned). Call :meth:`step` in your own
    loop (tests) or :meth:`run` (the ``cableloop sim`` process)."""

    def __init__(self, bus: can.BusABC, *, mech: Mechanism, sim: SimSection, period: float,
                 node_ids: tuple[int, ...], faults: tuple[FaultSpec, ...] = (), command_timeout: float,
                 status_period: float, safe_decel: float = 12.0, safe_ramp: float = 0.05, mode: str = "lockstep",
                 clock: Callable[[], float] = time.monotonic,
                 on_truth: Callable[[Truth], None] | None = None, wall_fallback: bool = True,
                 truth_period: float = 0.0, fd: bool = False, node_impl: str | None = None) -> None:
        """``mech``: the plant's mechanism, pulleys where they are mounted (``compose.Rig.plant_mech``);
        ``period``: the control period T (s), one lockstep CMD's worth of physics;
        ``node_ids``: node id of actuator i; ``command_timeout``/``status_period``: the
        nodes' watchdog and STATUS period (s, ``[can]``); ``safe_decel``, ``safe_ramp``: their
        safe state's braking (m/s²) and its build-up time (s, ``[can]``); ``fd``: the nodes send CAN FD frames;
        ``node_impl``: the nodes' logic, ``python`` or ``c`` (default ``[sim] node_impl``)."""
        self.fd = fd
        self.bus, self.mode, self.clock = bus, mode, clock
        self.sim_params, self.command_timeout = sim, command_timeout
        # Lockstep without CMDs for command_timeout of wall clock: follow the wall clock (a dead
        # controller in another process). Off when the caller pumps the simulator itself.
        self.wall_fallback = wall_fallback
        s = sim
        self.mech = mech
        self.plant = Plant(self.mech, plant_params(s), gravity=None if s.gravity is None else np.array(s.gravity))
        self.faults: tuple[FaultSpec, ...] = tuple(faults)
        self.node_ids = list(node_ids)
        self.bank = make_bank(s.node_impl if node_impl is None else node_impl, self.node_ids,
                              command_timeout=command_timeout, status_period=status_period, safe_decel=safe_decel,
                              safe_ramp=safe_ramp)
        self.bank.boot()
        self.nodes = self.bank.nodes  # node i, for what is per node (one list, kept by the bank)
        self.period = period
        self.rng = np.random.default_rng(s.seed)
        self.stats = SimStats()
        self.on_truth = on_truth
        self.truth_period = truth_period  # s of simulated time between on_truth calls (0: every frame)
        self._last_truth = -float("inf")
        self.sensors = Sensors(s, self.mech.n, self.mech.d, self.rng)
        self._inputs: tuple[list[float], list[int]] = ([], [])  # last (fm, hold) given to the plant
        self._delayed: list[tuple[float, can.Message]] = []
        self._held: dict[int, list[can.Message]] = {}  # node -> frames a burst fault holds back
        self._last_cmd_wall = clock()
        self._idle_wall = 0.0
        self._wall0 = clock()
        self._node_now = 0.0  # the latest time the nodes were given (s, simulator time)
        self._sim0 = 0.0
        self._rates = {name: max((float(f["rate"]) for f in self.faults if f.name == name), default=0.0)
                       for name in ("drop", "delay")}
        for way in ("to_nodes", "from_nodes"):  # corrupt: per direction (dir=both is both)
            self._rates["corrupt_" + way] = max((float(f["rate"]) for f in self.faults if f.name == "corrupt"
                                                 and f["dir"] in ("both", way)), default=0.0)
        self._timed = any(f.name in ("silent", "burst", "jump", "freeze", "break", "reboot") for f in self.faults)
        self._rebooted: set[int] = set()  # reboot faults done (index into faults)
        self._lossy = any(v > 0 for v in self._rates.values())
        for f in self.faults:
            if f.name == "saturate":
                self.plant.force_max[int(f["node"]) - 1] = float(f["force"])
        self._force_limits = [f + 1e-9 for f in self.plant.force_max.tolist()]  # over-force above this

    # ----------------------------------------------------------------- faults
    def _active(self, name: str) -> list[FaultSpec]:
        if not self._timed:
            return []
        t = self.plant.t
        return [f for f in self.faults if f.name == name and float(f.params.get("at", 0.0)) <= t
                and (name != "jump" or t < float(f.params.get("at", 0.0)) + float(f["duration"]))]

    def _put(self, msg: can.Message) -> None:
        """Onto the bus, counted (udp_multicast's loopback of our own frames is dropped by
        ``firmware_iface.bus.OwnEchoFilter``, as on a CAN bus)."""
        if self.fd:
            msg.is_fd = msg.bitrate_switch = True
        self.bus.send(msg)
        self.stats.frames_out += 1

    def _send(self, msg: can.Message, node: int) -> None:
        if not (self._lossy or self._timed):  # the common case: no fault configured
            self._put(msg)
            return
        if any(int(f["node"]) == node for f in self._active("silent")):
            return
        if self._holding(node):
            self._held.setdefault(node, []).append(msg)  # sent in order when the hold ends
            self.stats.delayed += 1
            return
        self._release_held(node)  # a held backlog goes out before anything newer
        r = self._rates
        if r["drop"] and self.rng.random() < r["drop"]:
            self.stats.dropped += 1
            return
        if r["corrupt_from_nodes"] and self.rng.random() < r["corrupt_from_nodes"]:
            self._flip(msg)
        if r["delay"] and self.rng.random() < r["delay"]:
            by = max(float(f["by"]) for f in self.faults if f.name == "delay")
            self.stats.delayed += 1
            self._delayed.append((self._now() + by, msg))  # released by _housekeeping
            return
        self._put(msg)

    def _holding(self, node: int) -> bool:
        """A ``burst`` fault holds back what ``node`` sends, now."""
        t = self.plant.t
        return any(int(f["node"]) == node and t < float(f["at"]) + float(f["duration"])
                   for f in self._active("burst"))

    def _release_held(self, node: int | None = None) -> None:
        """Send the backlog of nodes whose burst hold is over (``node``: just that one)."""
        for n in [node] if node is not None else list(self._held):
            if self._held.get(n) and not self._holding(n):
                for msg in self._held.pop(n):
                    self._put(msg)

    def _flip(self, msg: can.Message) -> None:
        bit = int(self.rng.integers(8 * len(msg.data)))
        msg.data[bit // 8] ^= 1 << (bit % 8)
        self.stats.corrupted += 1

    # ---------------------------------------------------------------- sensors
    def _sensors(self, yl: list[float], back: float = 0.0) -> tuple[list[float], list[float]]:
        """The nodes' readings now (``Sensors.read``) with the sensor faults active."""
        if self._timed:
            return self.sensors.read(yl, back, self._active("jump"), self._active("freeze"))
        return self.sensors.read(yl, back)

    # ------------------------------------------------------------------ core
    def _apply_plant_inputs(self) -> None:
        nodes = self.nodes
        fm = [n.force_setpoint for n in nodes]
        hold = [0 if n.applies_force else 1 for n in nodes]
        if fm != self._inputs[0] or hold != self._inputs[1]:
            self.plant.set_inputs(fm, hold, [n.safe_decel for n in nodes], [n.safe_ramp for n in nodes])
            self._inputs = (fm, hold)
        for f in self._active("break"):
            c = str(f["cable"])
            k = (0 if c[0] == "a" else self.mech.n) + int(c[1]) - 1
            self.plant.broken[k] = 1

    @property
    def node_impl(self) -> str:
        """The nodes' logic: ``python`` or ``c``."""
        return self.bank.impl

    def _reboots(self) -> None:
        """``reboot`` faults: the node's logic starts afresh (BOOT, self-test, READY), once."""
        for k, f in enumerate(self.faults):
            if f.name == "reboot" and k not in self._rebooted and self.plant.t >= float(f["at"]):
                self._rebooted.add(k)
                i = int(f["node"]) - 1
                self.bank.reboot(i)
                log.info("node %d rebooted at %.4f s (fault)", self.nodes[i].node, self.plant.t)

    def _local_faults(self, yl: list[float]) -> None:
        """Stroke and over-force faults of the nodes (``yl``: the plant state as a list)."""
        o, stroke = 2 * self.mech.d, self.sim_params.stroke
        x = yl[o: o + self.mech.n]
        fm = [n.force_setpoint for n in self.nodes]
        if max(x) <= stroke and min(x) >= -stroke and all(
                -lim <= f <= lim for f, lim in zip(fm, self._force_limits)):
            return  # the common case, in one pass
        for i, n in enumerate(self.nodes):
            if n.state is State.FAULT:
                continue
            if abs(x[i]) > stroke:
                n.raise_fault(Fault.STROKE_LIMIT)
            elif n.applies_force and abs(n.force_setpoint) > self._force_limits[i]:
                n.raise_fault(Fault.OVER_FORCE)
            if n.state is State.FAULT:  # raise_fault changed it
                self.stats.node_faults[n.node] = n.fault.name

    def _now(self) -> float:
        """The simulator's time: simulated in lockstep (so delays are deterministic), else wall."""
        return self.plant.t if self.mode == "lockstep" else self.clock() - self._wall0

    def _advance_to(self, t_sim: float) -> None:
        dt = t_sim - self.plant.t
        if dt > 0:
            self.plant.advance(dt)

    def _handle(self, msg: can.Message) -> None:
        self.stats.frames_in += 1
        r = self._rates
        if self._lossy and r["drop"] and self.rng.random() < r["drop"]:
            self.stats.dropped += 1
            if msg.arbitration_id == CMD_ID:
                self._last_cmd_wall = self.clock()  # the controller is alive, the frame was lost
            if msg.arbitration_id == CMD_ID and self.mode == "lockstep" and self.stats.cmds:
                # A lost frame loses its data, not the time it marked: the plant still
                # advances one period (the nodes just never see this CMD).
                self._advance_to(self.plant.t + self.period)
                self._housekeeping(self.plant.t)
            return
        if self._lossy and r["corrupt_to_nodes"] and self.rng.random() < r["corrupt_to_nodes"]:
            msg = can.Message(arbitration_id=msg.arbitration_id, data=bytearray(msg.data),
                              is_extended_id=msg.is_extended_id)
            self._flip(msg)
        is_cmd = msg.arbitration_id == CMD_ID
        if is_cmd and self.mode == "lockstep":
            self._advance_to(self.plant.t + self.period if self.stats.cmds else self.plant.t)
            now = self.plant.t
        elif self.mode == "realtime":
            # The frame happened at its kernel RX instant, not when this process got to it: the
            # physics runs to that instant with the inputs held until then, and the nodes handle
            # it there (watchdog, sampling). A simulator process stalled for 20 ms catches up
            # frame by frame with the forces the hardware would have had, instead of applying a
            # queue of CMDs at once and sampling them all 20 ms late.
            latency = time.time() - msg.timestamp if msg.timestamp else 0.0
            t_rx = self.clock() - self._wall0 - (latency if 0.0 < latency < RX_HORIZON else 0.0)
            self._advance_to(t_rx)
            now = max(t_rx, self._node_now)  # the nodes' clock stays monotonic
        else:
            now = self._now()
        parsed: object = None
        if self.bank.needs_parse:
            try:
                parsed = parse(msg)  # once for all nodes
            except FrameError as e:
                parsed = e
        sampled = self.bank.on_frame(msg, now, parsed)
        yl = self.plant.y.tolist()  # the state the nodes see for this frame
        if True in sampled:
            if is_cmd:
                self.stats.cmds += 1
            back = 0.0
            if self.mode == "realtime":
                # Sample at the SYNC's reception instant `now`: the physics stands at plant.t, on
                # whole steps (up to half a step off), or past `now` if it ran while the frame
                # waited in the socket (then first order, up to 5 ms back).
                back = self.plant.t - t_rx
                back = back if back < 0.005 else 0.0
            lm, de = self._sensors(yl, back)
            for i, n in enumerate(self.nodes):
                if sampled[i]:
                    self._send(n.feedback(lm[i], de[i]), n.node)
            if is_cmd and self.mode == "realtime" and msg.timestamp:
                self.stats.answer_latency.append(time.time() - msg.timestamp)
        if is_cmd:
            self._last_cmd_wall = self.clock()
        self._housekeeping(now, yl)

    def _housekeeping(self, now: float, yl: list[float] | None = None) -> None:
        """Watchdogs, local faults, plant inputs, STATUS, delayed frames, truth callback.
        ``yl``: ``plant.y.tolist()`` if the caller has it already."""
        self._node_now = max(self._node_now, now)
        if self._timed:
            self._reboots()
        self.bank.tick(now)
        self._local_faults(self.plant.y.tolist() if yl is None else yl)
        self._apply_plant_inputs()
        for i, due in enumerate(self.bank.status_due(now)):
            if due:
                n = self.nodes[i]
                force = float(self.plant.fm[i]) if n.applies_force else 0.0
                self._send(n.status(now, min(max(force, FORCE_RANGE[0]), FORCE_RANGE[1]),
                                    min(max(float(self.plant.xd[i]), VELOCITY_RANGE[0]), VELOCITY_RANGE[1])), n.node)
        if self._held:
            self._release_held()
        while self._delayed and self._delayed[0][0] <= now:
            self._put(self._delayed.pop(0)[1])
        if self.on_truth is not None and self.plant.t - self._last_truth >= self.truth_period:
            self._last_truth = self.plant.t
            self.on_truth(self.plant.truth())

    def idle_step(self, dt: float) -> None:
        """Let ``dt`` of simulated time pass with no frame (the caller's pump between runs):
        handles queued frames first, then advances the physics and runs the nodes' housekeeping."""
        while self.step(0.0):
            pass
        self._advance_to(self.plant.t + dt)
        self._housekeeping(self.plant.t)

    def step(self, timeout: float = 0.0) -> bool:
        """Handle at most one frame (waiting up to ``timeout``); advance time when idle.
        Returns True if a frame was handled."""
        before = self.clock()
        msg = self.bus.recv(timeout=timeout)
        if msg is not None:
            self._handle(msg)
            return True
        wall = self.clock()
        if self.mode == "realtime":
            # Idle: the physics runs on, but only to the instant before the wait. A process
            # stalled inside recv() (SIGSTOP, the VM) finds the frames that reached the kernel
            # meanwhile on its next call; they must still lie ahead of the physics, to be
            # handled at their RX instants. Running to "now" here had the plant coast the
            # whole stall on the last forces (40 ms: 8 mm RMS off the plan, cables slack).
            self._advance_to(before - self._wall0)
            self._housekeeping(self.plant.t)
        elif self.wall_fallback and wall - self._last_cmd_wall > self.command_timeout:
            # Lockstep without SYNCs: simulated time follows the wall clock 1:1.
            last = max(self._last_cmd_wall + self.command_timeout, self._idle_wall)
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
        """The plant's state now (ground truth: what no controller can see)."""
        return self.plant.truth()

    def pose(self) -> tuple[np.ndarray, float]:
        """The end-effector's true position (m, a copy) and the least cable tension over the
        last advance (N): the part of :meth:`truth` a lockstep driver records every cycle."""
        return self.plant.p.copy(), self.plant.min_tension()

    # ------------------------------------------------------------- lockstep API
    @property
    def now(self) -> float:
        """Simulated time (s)."""
        return float(self.plant.t)

    def pump(self, wait: float = 0.05) -> None:
        """Lockstep: handle the next frame (waiting up to ``wait`` s of wall clock for it,
        e.g. the CMD just sent over a bus with latency), then everything queued behind it."""
        before = self.stats.frames_in
        end = time.monotonic() + wait
        while self.stats.frames_in == before and time.monotonic() < end:
            self.step(timeout=0.002)
        while self.step(0.0):
            pass
