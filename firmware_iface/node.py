"""The actuator node's protocol logic, as firmware must implement it.

Pure logic with the clock passed in: the simulator's virtual nodes run this
class unchanged; firmware authors port it (PROTOCOL.md is its prose form).

Rules:
- Only a *valid* CMD (CRC, DLC, ranges, fresh counter) is applied and feeds the
  watchdog; it is also the SYNC: the node samples and answers with FBn, whose
  Counter echoes the CMD's (so a late answer is never taken for a newer SYNC's).
- ENABLED and no valid CMD for ``command_timeout`` → FAULT/COMMAND_TIMEOUT.
- An ESTOP frame (id 0) is obeyed whatever its content: any doubt → safe state.
- FAULT is left only by NODE_CTRL clear_fault, and then to READY.
- STATUSn every ``status_period`` and at once on every state change.

Times are compared in whole microseconds (``round(now·1e6)``), as firmware's integer clock
does: this class and the C logic ``c/cl_node.c`` are one specification (a differential test
holds them equal), down to the watchdog's boundary.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import can

from cableloop.firmware_iface.codec import CMD_ID, ESTOP_ID, FB_BASE, NODE_CTRL_ID, FrameError, RejectCounter
from cableloop.firmware_iface.e2e import E2E_REASONS, REJECTS_MODULO, CounterCheck
from cableloop.firmware_iface.frames import (
    CTRL_CLEAR_FAULT,
    CTRL_DISABLE,
    CTRL_ENABLE,
    Command,
    Estop,
    Frame,
    NodeCtrl,
    make_status,
    message,
    packer,
    parse,
)
from cableloop.firmware_iface.states import SAFE_STATES, Event, Fault, Mode, State, next_state

__all__ = ["NodeLogic", "NodeParams", "to_micros"]

CONTROLLER_IDS = frozenset((ESTOP_ID, CMD_ID, NODE_CTRL_ID))  # the frames a node obeys


def to_micros(t: float) -> int:
    """A time in whole microseconds (the clock firmware has)."""
    return max(0, round(t * 1e6))


@dataclass
class NodeLogic:
    """Protocol state of one node. Times in s on the caller's clock."""

    node: int
    command_timeout: float = 0.050
    status_period: float = 0.050
    safe_decel: float = 12.0
    """m/s², the safe state's braking of the carriage from its motion at entry to rest"""
    safe_ramp: float = 0.05
    """s, the safe state builds its braking up over this time (no step in acceleration)"""
    state: State = State.BOOT
    fault: Fault = Fault.NONE
    mode: Mode = Mode.DISABLED
    force_setpoint: float = 0.0
    rejects: RejectCounter = field(default_factory=RejectCounter)  # every rejected frame, by reason
    e2e_rejects: int = 0  # frames for this node (CMD, NODE_CTRL, ESTOP) failing E2E: STATUS Rejects
    last_valid_cmd: float | None = None
    """s, the last valid CMD (or the enable): the watchdog's start"""
    _cmd_counter: CounterCheck = field(default_factory=CounterCheck)
    _ctrl_counter: CounterCheck = field(default_factory=CounterCheck)
    _sync_counter: int = 0
    _status_counter: int = 0
    _last_status: float | None = None
    _state_changed: bool = True

    # ---------------------------------------------------------------- events
    def __post_init__(self) -> None:
        self._fb_pack = packer(f"FB{self.node}")  # the per-cycle frame: no lookups
        self._timeout_us = to_micros(self.command_timeout)
        self._period_us = to_micros(self.status_period)

    def _event(self, ev: Event, fault: Fault = Fault.NONE) -> None:
        new = next_state(self.state, ev)
        if new is State.FAULT and self.state is not State.FAULT:
            self.fault = fault
        if ev is Event.CLEAR_FAULT and new is State.READY:
            self.fault = Fault.NONE
        if new is not self.state:
            self.state = new
            self._state_changed = True
            if new is not State.ENABLED:
                self.mode, self.force_setpoint = Mode.DISABLED, 0.0

    def boot(self) -> None:
        self._event(Event.BOOTED)

    def raise_fault(self, fault: Fault) -> None:
        """A local fault (over-force, stroke, sensor, bus): FAULT at once."""
        self._event(Event.FAULT, fault)

    def _reject(self, reason: str, arbitration_id: int) -> None:
        """Count a rejected frame; an E2E failure of a frame for this node also goes into
        STATUS ``Rejects`` (the controller's E2E limit counts it: PROTOCOL.md *Rejects*)."""
        self.rejects[reason] += 1
        if reason in E2E_REASONS and arbitration_id in CONTROLLER_IDS:
            self.e2e_rejects += 1

    def on_frame(self, msg: can.Message, now: float, parsed: Frame | FrameError | None = None) -> bool:
        """Handle one received frame; True if it was a valid CMD (sample and send FBn now).

        ``parsed``: the result of ``frames.parse(msg)`` (a frame or the FrameError it
        raised) when the caller has parsed it already (one parse for several nodes)."""
        if parsed is None:
            try:
                parsed = parse(msg)
            except FrameError as e:
                parsed = e
        if msg.arbitration_id == ESTOP_ID and not msg.is_extended_id and not msg.is_error_frame:
            if isinstance(parsed, FrameError):
                self._reject(parsed.reason, msg.arbitration_id)  # counted, but obeyed all the same
            self._event(Event.ESTOP, Fault.ESTOP)
            return False
        if isinstance(parsed, FrameError):
            self._reject(parsed.reason, msg.arbitration_id)
            return False
        frame = parsed
        if isinstance(frame, Command):
            bad = self._cmd_counter.check(frame.counter)
            if bad:
                self._reject(bad, msg.arbitration_id)
                return False
            self.last_valid_cmd = now
            self._sync_counter = frame.counter  # FBn echoes it: the controller matches answer to SYNC
            if self.state is State.ENABLED:
                self.mode = frame.modes[self.node - 1]
                self.force_setpoint = frame.forces[self.node - 1]
            return True
        if isinstance(frame, NodeCtrl) and frame.node in (0, self.node):
            bad = self._ctrl_counter.check(frame.counter)
            if bad:
                self._reject(bad, msg.arbitration_id)
                return False
            if frame.command == CTRL_ENABLE and self.state is State.READY:
                self.last_valid_cmd = now  # the watchdog starts at enable
                self._event(Event.ENABLE)
            elif frame.command == CTRL_DISABLE:
                self._event(Event.DISABLE)
            elif frame.command == CTRL_CLEAR_FAULT:
                self._event(Event.CLEAR_FAULT)
            return False
        if isinstance(frame, Estop):  # pragma: no cover - handled above
            return False
        return False  # other nodes' FB/STATUS: not for us

    def tick(self, now: float) -> None:
        """Watchdog: call at least every millisecond."""
        if self.state is State.ENABLED and (self.last_valid_cmd is None
                                            or to_micros(now) - to_micros(self.last_valid_cmd) > self._timeout_us):
            self._event(Event.FAULT, Fault.COMMAND_TIMEOUT)

    # ---------------------------------------------------------------- outputs
    @property
    def applies_force(self) -> bool:
        """True when the actuator follows ``force_setpoint``; else the safe state: the carriage
        brakes from its motion at that instant to rest at ``safe_decel``, built up over ``safe_ramp``,
        then holds (PROTOCOL.md, Safe state)."""
        return self.state is State.ENABLED and self.mode is Mode.FORCE

    @property
    def in_safe_state(self) -> bool:
        return self.state in SAFE_STATES or self.mode is not Mode.FORCE

    def feedback(self, position: float, deflection: float) -> can.Message:
        """FBn answering the last valid CMD; its Counter is that CMD's Counter (the SYNC it sampled)."""
        return message(FB_BASE + self.node, self._fb_pack(self._sync_counter, position, deflection))

    def status_due(self, now: float) -> bool:
        return (self._state_changed or self._last_status is None
                or to_micros(now) - to_micros(self._last_status) >= self._period_us)

    def status(self, now: float, force: float, velocity: float) -> can.Message:
        """STATUSn; ValueError (and nothing changed) if force or velocity is outside the DBC range."""
        counter = (self._status_counter + 1) & 0xF
        msg = make_status(self.node, counter, self.state, self.fault, force, velocity,
                          self.e2e_rejects % REJECTS_MODULO)
        self._last_status, self._state_changed, self._status_counter = now, False, counter
        return msg


@dataclass(frozen=True)
class NodeParams:
    """The node parameters of ``[can]`` (s, s, m/s², s)."""

    command_timeout: float
    status_period: float
    safe_decel: float
    safe_ramp: float

    def node(self, node: int) -> NodeLogic:
        return NodeLogic(node, command_timeout=self.command_timeout, status_period=self.status_period,
                         safe_decel=self.safe_decel, safe_ramp=self.safe_ramp)
