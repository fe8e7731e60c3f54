"""Frame codec, compiled once from ``cableloop.dbc``.

cantools parses the DBC; :class:`Codec` turns each message's signal layout
into a generated straight-line Python packer and unpacker (shift/mask per
signal on one ``int.from_bytes``, every signal little endian; the CRC unrolled
with the id folded in), so the per-cycle path has no loops or lookups. Scaling is cantools':
``raw = round((value - offset)/scale)``, ``value = raw·scale + offset``, and
values outside the DBC's [min, max] raise (strict, like ``cantools encode``).
Tests check every message byte for byte against cantools.

Frames that fail a check raise :class:`FrameError` whose ``reason`` is one of
``REJECT_REASONS``; :class:`RejectCounter` counts them per reason.
"""

from __future__ import annotations

import functools
import keyword
import math
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cantools

from cableloop.firmware_iface.e2e import _TABLE as _CRC_TABLE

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


class RejectCounter(Counter[str]):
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


@functools.cache
def load_database(path: str = str(DBC_PATH)) -> cantools.database.can.Database:
    """The cantools database (strict parsing: overlapping signals are errors)."""
    db = cantools.database.load_file(path, strict=True)
    if not isinstance(db, cantools.database.can.Database):
        raise ValueError(f"{path}: not a CAN database")
    return db


def _check_crc_layout(msg: _Msg) -> None:
    crc = msg.signals[0] if msg.signals else None
    if crc is None or (crc.name, crc.start, crc.length) != ("Crc", 0, 8):
        raise ValueError(f"{msg.name}: the codec expects Crc as the first signal, bits 0-7")


def _crc_expr(frame_id: int, length: int, word: str) -> str:
    """Source of ``frame_crc`` (before its final ^0xFF) for a payload held as the int
    ``word``: the id's two bytes folded into a constant, the payload bytes unrolled."""
    c = _CRC_TABLE[0xFF ^ (frame_id & 0xFF)]
    c = _CRC_TABLE[c ^ ((frame_id >> 8) & 0xFF)]
    expr = str(c)
    for k in range(1, length):
        expr = f"_crc_T[{expr} ^ (({word} >> {8 * k}) & 255)]"
    return expr


def _lit(x: float) -> str:
    """Python source for the number ``x`` (the DBC's bounds; an absent bound is infinite)."""
    return repr(x) if math.isfinite(x) else ("float('inf')" if x > 0 else "float('-inf')")


def _compile(source: str, fname: str, filename: str) -> Callable[..., Any]:
    scope: dict[str, Any] = {"_crc_T": tuple(_CRC_TABLE), "_FrameError": FrameError}
    exec(compile(source, filename, "exec"), scope)  # noqa: S102 - source built above from the DBC
    fn = scope[fname]
    fn.__source__ = source  # what it runs, for the curious (and for tests)
    return fn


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
        in DBC order (same scaling, range errors and CRC as :meth:`encode`).

        The function is generated from the DBC layout as straight-line Python (one
        shift/mask per signal, the CRC unrolled): the per-cycle path has no loops."""
        msg = self.by_name[name]
        sigs = [s for s in msg.signals if s.name != "Crc"]
        _check_crc_layout(msg)
        for s in sigs:
            if not s.name.isidentifier() or keyword.iskeyword(s.name) or s.name.startswith("_"):
                raise ValueError(f"{name}.{s.name}: signal names must be identifiers not starting with '_'")
        # parameters are the signal names: a missing value raises TypeError naming the signal
        body = [f"def pack({', '.join(s.name for s in sigs)}):"]
        terms = []
        for s in sigs:
            v = s.name
            body.append(f"    if not ({_lit(s.minimum)} <= {v} <= {_lit(s.maximum)}): "
                        f"raise ValueError(f'{name}.{v}: {{{v}!r}} outside [{s.minimum}, {s.maximum}]')")
            scaled = v if s.offset == 0 else f"({v} - {s.offset!r})"
            raw = f"round({scaled})" if s.scale == 1 else f"round({scaled} / {s.scale!r})"
            terms.append(f"((({raw}) & {(1 << s.length) - 1}) << {s.start})")
        body.append(f"    _word = {' | '.join(terms) if terms else '0'}")
        body.append(f"    return (_word | ({_crc_expr(msg.frame_id, msg.length, '_word')} ^ 255))"
                    f".to_bytes({msg.length}, 'little')")
        return _compile("\n".join(body), "pack", f"<packer {name}>")

    def unpacker(self, arbitration_id: int) -> Callable[[bytes | bytearray], tuple[Any, ...]] | None:
        """A fast :meth:`decode` for one id: all signals (``Crc`` first) as a tuple in DBC
        order, with the same DLC, CRC and range checks (FrameError). None for unknown ids.
        Generated from the DBC like :meth:`packer`."""
        msg = self.by_id.get(arbitration_id)
        if msg is None:
            return None
        _check_crc_layout(msg)
        length, name = msg.length, msg.name
        body = ["def unpack(data):",
                f"    if len(data) != {length}: raise _FrameError('dlc', "
                f"f'{name} (0x{arbitration_id:03X}): DLC {{len(data)}}, expected {length}')",
                "    _word = int.from_bytes(data, 'little')",
                f"    if data[0] != ({_crc_expr(arbitration_id, length, '_word')} ^ 255): "
                f"raise _FrameError('crc', '{name} (0x{arbitration_id:03X}): bad CRC')"]
        outs = []
        for k, s in enumerate(msg.signals):
            body.append(f"    r{k} = (_word >> {s.start}) & {(1 << s.length) - 1}")
            if s.signed:
                body.append(f"    if r{k} >> {s.length - 1}: r{k} -= {1 << s.length}")
            scale, offset = (int(s.scale), int(s.offset)) if s.integer else (s.scale, s.offset)
            expr = f"r{k}" if scale == 1 else f"r{k} * {scale!r}"
            expr = expr if offset == 0 else f"{expr} + {offset!r}"
            body.append(f"    v{k} = {expr}")
            # the check is left out only where no raw value can fail it (FP scaling is monotonic)
            rmin, rmax = (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if s.signed else (0, (1 << s.length) - 1)
            if not (s.minimum <= rmin * scale + offset and rmax * scale + offset <= s.maximum):
                body.append(f"    if not ({_lit(s.minimum)} <= v{k} <= {_lit(s.maximum)}): raise _FrameError("
                            f"'range', f'{name}.{s.name} = {{v{k}}} outside [{s.minimum}, {s.maximum}]')")
            outs.append(f"v{k}")
        body.append(f"    return ({', '.join(outs)},)")
        return _compile("\n".join(body), "unpack", f"<unpacker {name}>")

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


@functools.cache
def codec() -> Codec:
    """The project's codec (one per process)."""
    return Codec()
