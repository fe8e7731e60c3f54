"""Typed frames of the protocol, built and parsed through the DBC codec.

``make_*`` build a ``can.Message`` without I/O (the moteus way: one command
object per node per tick, sent in one go); :func:`parse` turns a received
message into one of the dataclasses or raises :class:`FrameError`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import can

from cableloop.firmware_iface.codec import (
    CMD_ID,
    ESTOP_ID,
    FB_BASE,
    NODE_CTRL_ID,
    STATUS_BASE,
    FrameError,
    codec,
    fb_id,
    status_id,
)
from cableloop.firmware_iface.e2e import REJECTS_MODULO
from cableloop.firmware_iface.states import Fault, Mode, State

__all__ = ["signal_range", "message", "Command", "Feedback", "Status", "NodeCtrl", "Estop", "Frame", "make_cmd",
           "make_feedback",
           "make_status", "make_node_ctrl", "make_estop", "parse", "saturate", "CTRL_ENABLE", "CTRL_DISABLE",
           "CTRL_CLEAR_FAULT", "MAX_NODES", "packer"]

MAX_NODES = 3
CTRL_ENABLE, CTRL_DISABLE, CTRL_CLEAR_FAULT = 1, 2, 3


@dataclass(frozen=True)
class Command:
    """CMD: force setpoints ``fm`` (N) and modes for nodes 1..3; also the SYNC."""

    counter: int
    modes: tuple[Mode, Mode, Mode]
    forces: tuple[float, float, float]


@dataclass(frozen=True)
class Feedback:
    """FBn: actuator displacement ``lm`` and spring deformation ``δ`` (m)."""

    node: int
    counter: int
    position: float
    deflection: float


@dataclass(frozen=True)
class Status:
    """STATUSn (heartbeat): state, fault, measured force (N), velocity (m/s), rejected-frame count."""

    node: int
    counter: int
    state: State
    fault: Fault
    force: float
    velocity: float
    rejects: int


@dataclass(frozen=True)
class NodeCtrl:
    counter: int
    command: int  # CTRL_ENABLE, CTRL_DISABLE, CTRL_CLEAR_FAULT
    node: int  # 0: all nodes


@dataclass(frozen=True)
class Estop:
    counter: int
    reason: int


Frame = Command | Feedback | Status | NodeCtrl | Estop


def signal_range(message: str, signal: str) -> tuple[float, float]:
    """The DBC's ``[minimum, maximum]`` of ``message.signal`` (physical units)."""
    s = next(s for s in codec().by_name[message].signals if s.name == signal)
    return s.minimum, s.maximum


def saturate(message: str, signal: str, value: float) -> tuple[float, bool]:
    """Clamp ``value`` to the DBC range of ``message.signal``: (value, was_clamped).

    The codec itself is strict; callers that want saturation (the controller's
    force limit) ask for it here, explicitly, and count it."""
    s = next(s for s in codec().by_name[message].signals if s.name == signal)
    clamped = min(max(value, s.minimum), s.maximum)
    return clamped, clamped != value


_new = can.Message.__new__


def message(arbitration_id: int, data: bytes) -> can.Message:
    """``can.Message(arbitration_id=…, data=…, is_extended_id=False)``, its slots set directly
    (a quarter of the constructor's cost: frames are built every cycle)."""
    m = _new(can.Message)
    m.timestamp = 0.0
    m.arbitration_id = arbitration_id
    m.is_extended_id = False
    m.is_remote_frame = False
    m.is_error_frame = False
    m.channel = None
    m.is_fd = False
    m.is_rx = True
    m.bitrate_switch = False
    m.error_state_indicator = False
    m.data = bytearray(data)
    m.dlc = len(m.data)
    return m


_ORDER = {"CMD": ("Counter", "Mode1", "Mode2", "Mode3", "Force1", "Force2", "Force3"),
          "FB": ("Counter", "Position", "Deflection"),
          "STATUS": ("Counter", "State", "Fault", "Force", "Velocity", "Rejects")}


@functools.cache
def packer(name: str) -> Callable[..., bytes]:
    """Positional packer of ``name``; the argument order below is checked against the DBC."""
    expected = _ORDER[name.rstrip("0123456789")]
    got = codec().signal_order(name)
    if got != expected:
        raise RuntimeError(f"cableloop.dbc: {name} signals are {got}, frames.py packs {expected}")
    return codec().packer(name)


def make_cmd(counter: int, modes: Sequence[int], forces: Sequence[float]) -> can.Message:
    """CMD for up to three nodes (missing slots: disabled, 0 N)."""
    m = list(modes) + [Mode.DISABLED] * (MAX_NODES - len(modes))
    f = list(forces) + [0.0] * (MAX_NODES - len(forces))
    return message(CMD_ID, packer("CMD")(counter & 0xF, int(m[0]), int(m[1]), int(m[2]),
                                       float(f[0]), float(f[1]), float(f[2])))


def make_feedback(node: int, counter: int, position: float, deflection: float) -> can.Message:
    return message(fb_id(node), packer(f"FB{node}")(counter & 0xF, position, deflection))


def make_status(node: int, counter: int, state: State, fault: Fault, force: float, velocity: float,
                rejects: int) -> can.Message:
    return message(status_id(node), packer(f"STATUS{node}")(counter & 0xF, int(state), int(fault), force, velocity,
                                                          int(rejects) % REJECTS_MODULO))


def make_node_ctrl(counter: int, command: int, node: int = 0) -> can.Message:
    return message(NODE_CTRL_ID, codec().encode("NODE_CTRL", {"Counter": counter & 0xF, "Command": command,
                                                            "Node": node}))


def make_estop(counter: int, reason: int = 0) -> can.Message:
    return message(ESTOP_ID, codec().encode("ESTOP", {"Counter": counter & 0xF, "Reason": reason}))


_MODES = {int(m): m for m in Mode}  # Mode(raw) is an order of magnitude slower than a dict


@functools.cache
def _unpacker(aid: int) -> Callable[[bytes | bytearray], tuple[Any, ...]] | None:
    """Positional decoder of id ``aid`` (Crc first); field order checked against the DBC."""
    c = codec()
    msg = c.by_id.get(aid)
    if msg is None:
        return None
    kind = msg.name.rstrip("0123456789")
    if kind in _ORDER and ("Crc",) + _ORDER[kind] != tuple(sg.name for sg in msg.signals):
        raise RuntimeError(f"cableloop.dbc: {msg.name} signal order changed; frames.py decodes {_ORDER[kind]}")
    return c.unpacker(aid)


def parse(msg: can.Message) -> Frame:
    """Typed frame of a received message; raises FrameError (reason, detail)."""
    if msg.is_error_frame:
        raise FrameError("error_frame", "CAN error frame")
    if msg.is_remote_frame:
        raise FrameError("remote", f"remote frame 0x{msg.arbitration_id:03X}")
    if msg.is_extended_id:
        raise FrameError("unknown_id", f"extended id 0x{msg.arbitration_id:08X}")
    aid = msg.arbitration_id
    unpack = _unpacker(aid)
    if unpack is None:
        raise FrameError("unknown_id", f"id 0x{aid:03X} is not in the DBC")
    v = unpack(msg.data)
    if aid == CMD_ID:  # Crc, Counter, Mode1..3, Force1..3
        return Command(v[1], (_MODES[v[2]], _MODES[v[3]], _MODES[v[4]]), (v[5], v[6], v[7]))
    if FB_BASE < aid <= FB_BASE + MAX_NODES:  # Crc, Counter, Position, Deflection
        return Feedback(aid - FB_BASE, v[1], v[2], v[3])
    if STATUS_BASE < aid <= STATUS_BASE + MAX_NODES:  # Crc, Counter, State, Fault, Force, Velocity, Rejects
        return Status(aid - STATUS_BASE, v[1], State(v[2]), Fault(v[3]), v[4], v[5], v[6])
    name, d = codec().decode(aid, msg.data)  # the rare frames: by name
    if aid == NODE_CTRL_ID:
        return NodeCtrl(d["Counter"], d["Command"], d["Node"])
    if aid == ESTOP_ID:
        return Estop(d["Counter"], d["Reason"])
    raise FrameError("unknown_id", f"{name} has no typed frame")  # pragma: no cover
