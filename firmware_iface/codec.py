"""Frame codec, compiled once from ``cableloop.dbc``.

cantools parses the DBC; :class:`Codec` turns each message's signal layout
into shift/mask tables so the per-cycle path is integer arithmetic on one
``int.from_bytes`` (every signal is little endian). Scaling is cantools':
``raw = round((value - offset)/scale)``, ``value = raw·scale + offset``, and
values outside the DBC's [min, max] raise (strict, like ``cantools encode``).
Tests check every message byte for byte against cantools.

Frames that fail a check raise :class:`FrameError` whose ``reason`` is one of
``REJECT_REASONS``; :class:`RejectCounter` counts them per reason.
"""

from __future__ import annotations

import functools
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import cantools

from firmware_iface.e2e import frame_crc

__all__ = ["DBC_PATH", "FrameError", "REJECT_REASONS", "RejectCounter", "Codec", "codec", "load_database",
           "ESTOP_ID", "CMD_ID", "NODE_CTRL_ID", "FB_BASE", "STATUS_BASE", "fb_id", "status_id"]

DBC_PATH = Path(__file__).with_name("cableloop.dbc")

ESTOP_ID = 0x000
CMD_ID = 0x010
NODE_CTRL_ID = 0x020
FB_BASE = 0x100
STATUS_BASE = 0x700


def fb_id(node: int) -> int:
    return FB_BASE + node


def status_id(node: int) -> int:
    return STATUS_BASE + node


REJECT_REASONS = ("unknown_id", "dlc", "crc", "range", "repeated", "out_of_order", "remote", "error_frame")


class FrameError(ValueError):
    """A received frame failed a protocol check; ``reason`` in REJECT_REASONS."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


class RejectCounter(Counter):
    """Rejected frames per reason (a ``collections.Counter``)."""

    def as_dict(self) -> dict[str, int]:
        return {r: int(self.get(r, 0)) for r in REJECT_REASONS}


@dataclass(frozen=True)
class _Sig:
    name: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    minimum: float
    maximum: float
    integer: bool  # scale and offset are integers: values are ints


@dataclass(frozen=True)
class _Msg:
    name: str
    frame_id: int
    length: int
    signals: tuple[_Sig, ...]


@functools.lru_cache(maxsize=None)
def load_database(path: str = str(DBC_PATH)) -> cantools.database.can.Database:
    """The cantools database (strict parsing: overlapping signals are errors)."""
    return cantools.database.load_file(path, strict=True)


class Codec:
    """Encode/decode every message of the DBC, with the E2E CRC filled/checked."""

    def __init__(self, path: str = str(DBC_PATH)) -> None:
        db = load_database(path)
        self.by_id: dict[int, _Msg] = {}
        self.by_name: dict[str, _Msg] = {}
        for m in db.messages:
            sigs = []
            for s in m.signals:
                if s.byte_order != "little_endian":
                    raise ValueError(f"{m.name}.{s.name}: the codec expects little-endian signals")
                integer = float(s.scale).is_integer() and float(s.offset).is_integer()
                sigs.append(_Sig(s.name, s.start, s.length, s.is_signed, s.scale, s.offset,
                                 s.minimum if s.minimum is not None else -float("inf"),
                                 s.maximum if s.maximum is not None else float("inf"), integer))
            msg = _Msg(m.name, m.frame_id, m.length, tuple(sigs))
            self.by_id[m.frame_id] = msg
            self.by_name[m.name] = msg
        # encode/decode go through the positional (un)packers: one implementation of the layout
        self._packers = functools.lru_cache(maxsize=None)(self.packer)
        self._unpackers = functools.lru_cache(maxsize=None)(self.unpacker)

    def encode(self, name: str, values: Mapping[str, float]) -> bytes:
        """Payload of message ``name``; ``Crc`` is computed (any given value ignored).

        Raises ValueError naming the signal if a value is missing or outside the DBC range.
        """
        order = self.signal_order(name)
        try:
            args = [values[k] for k in order]
        except KeyError as e:
            raise ValueError(f"{name}.{e.args[0]}: missing value") from None
        return self._packers(name)(*args)

    def packer(self, name: str) -> Callable[..., bytes]:
        """A fast ``encode`` for message ``name`` taking the non-CRC signals positionally,
        in DBC order (same scaling, range errors and CRC as :meth:`encode`)."""
        msg = self.by_name[name]
        table = tuple((s.name, s.start, (1 << s.length) - 1, s.scale, s.offset, s.minimum, s.maximum)
                      for s in msg.signals if s.name != "Crc")
        length, fid = msg.length, msg.frame_id

        def pack(*values: float) -> bytes:
            if len(values) != len(table):
                raise ValueError(f"{name}: {len(values)} values, expected {len(table)} ({[t[0] for t in table]})")
            word = 0
            for (sig, start, mask, scale, offset, lo, hi), v in zip(table, values):
                if not (lo <= v <= hi):
                    raise ValueError(f"{name}.{sig}: {v!r} outside [{lo}, {hi}]")
                word |= (round((v - offset) / scale) & mask) << start
            data = bytearray(word.to_bytes(length, "little"))
            data[0] = frame_crc(fid, data)
            return bytes(data)

        return pack

    def unpacker(self, arbitration_id: int) -> Callable[[bytes | bytearray], tuple[Any, ...]] | None:
        """A fast :meth:`decode` for one id: all signals (``Crc`` first) as a tuple in DBC
        order, with the same DLC, CRC and range checks (FrameError). None for unknown ids."""
        msg = self.by_id.get(arbitration_id)
        if msg is None:
            return None
        table = tuple((s.name, s.start, (1 << s.length) - 1, s.length, s.signed, s.scale, s.offset, s.minimum,
                       s.maximum, s.integer) for s in msg.signals)
        length, name = msg.length, msg.name

        def unpack(data: bytes | bytearray) -> tuple[Any, ...]:
            if len(data) != length:
                raise FrameError("dlc", f"{name} (0x{arbitration_id:03X}): DLC {len(data)}, expected {length}")
            if data[0] != frame_crc(arbitration_id, data):
                raise FrameError("crc", f"{name} (0x{arbitration_id:03X}): bad CRC")
            word = int.from_bytes(data, "little")
            out = []
            for sig, start, mask, nbits, signed, scale, offset, lo, hi, integer in table:
                raw = (word >> start) & mask
                if signed and raw >> (nbits - 1):
                    raw -= 1 << nbits
                v = raw * scale + offset
                if integer:
                    v = int(v)
                if not (lo <= v <= hi):
                    raise FrameError("range", f"{name}.{sig} = {v} outside [{lo}, {hi}]")
                out.append(v)
            return tuple(out)

        return unpack

    def signal_order(self, name: str) -> tuple[str, ...]:
        """Names of the non-CRC signals of ``name`` in the order :meth:`packer` takes them."""
        return tuple(s.name for s in self.by_name[name].signals if s.name != "Crc")

    def decode(self, arbitration_id: int, data: bytes | bytearray) -> tuple[str, dict[str, Any]]:
        """(message name, physical values) of a received frame; raises FrameError."""
        unpack = self._unpackers(arbitration_id)
        if unpack is None:
            raise FrameError("unknown_id", f"id 0x{arbitration_id:03X} is not in the DBC")
        msg = self.by_id[arbitration_id]
        return msg.name, dict(zip((sg.name for sg in msg.signals), unpack(data)))


@functools.lru_cache(maxsize=None)
def codec() -> Codec:
    """The project's codec (one per process)."""
    return Codec()
