"""End-to-end protection: CRC-8/SAE-J1850 and a 4-bit rolling counter.

Every protected frame carries ``Crc`` in byte 0 and ``Counter`` in the low
nibble of byte 1. The CRC covers the 11-bit frame id (as two bytes, little
endian: a frame copied onto another id fails) followed by bytes 1..DLC-1.
Parameters (CRC-8/SAE-J1850): poly 0x1D, init 0xFF, no reflection, xorout
0xFF; check value of b"123456789" is 0x4B. Same algorithm in ``c/cl_e2e.c``.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["crc8", "frame_crc", "CounterCheck", "COUNTER_MODULO", "MAX_COUNTER_GAP", "E2E_REASONS",
           "REJECTS_MODULO"]

E2E_REASONS = ("crc", "dlc", "range", "repeated", "out_of_order")
"""Reject reasons that are end-to-end failures (a frame corrupted, cut, lost in order or
replayed); a foreign id, a remote or an error frame is not."""

REJECTS_MODULO = 256
"""STATUS ``Rejects`` counts a node's E2E rejects modulo 256 (it wraps): the controller
takes differences between STATUS frames, unambiguous while < 256 rejects lie between two."""

COUNTER_MODULO = 16
MAX_COUNTER_GAP = 7
"""A counter that advanced by 1..7 is fresh (up to 6 frames lost); 0 is a repeat,
8..15 is stale/out of order."""


def _table() -> list[int]:
    out = []
    for byte in range(256):
        c = byte
        for _ in range(8):
            c = ((c << 1) ^ 0x1D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        out.append(c)
    return out


_TABLE = _table()


def crc8(data: bytes, init: int = 0xFF) -> int:
    """CRC-8/SAE-J1850 of ``data``."""
    c = init
    for b in data:
        c = _TABLE[c ^ b]
    return c ^ 0xFF


def frame_crc(arbitration_id: int, data: bytes | bytearray) -> int:
    """CRC of a protected frame: over the id (2 bytes LE) and ``data[1:]``."""
    c = _TABLE[0xFF ^ (arbitration_id & 0xFF)]
    c = _TABLE[c ^ ((arbitration_id >> 8) & 0xFF)]
    for b in data[1:]:
        c = _TABLE[c ^ b]
    return c ^ 0xFF


@dataclass
class CounterCheck:
    """Receiver side of the rolling counter, one per (sender, frame kind).

    ``check(c)`` returns ``None`` if fresh, else ``"repeated"`` or
    ``"out_of_order"``. After ``resync_after`` consecutive rejections the next
    frame with a *different* counter is accepted as a new sequence (a sender
    that rebooted); a repeated counter is never accepted.
    """

    resync_after: int = 3
    last: int | None = None
    _rejected_in_row: int = 0

    def check(self, counter: int) -> str | None:
        if self.last is None:
            self.last = counter
            return None
        gap = (counter - self.last) % COUNTER_MODULO
        if gap == 0:  # a repeat is never fresh, however often it comes (a stuck sender)
            self._rejected_in_row += 1
            return "repeated"
        if gap <= MAX_COUNTER_GAP or self._rejected_in_row >= self.resync_after:
            self.last, self._rejected_in_row = counter, 0
            return None
        self._rejected_in_row += 1
        return "out_of_order"

    def reset(self) -> None:
        self.last, self._rejected_in_row = None, 0
