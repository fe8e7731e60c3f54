"""Bus load of the cyclic traffic, from the DBC, with worst-case bit stuffing.

Classic CAN, 11-bit id, ``n`` data bytes: ``47 + 8n`` bits (SOF … IFS) plus
at most ``⌊(34 + 8n - 1)/4⌋`` stuff bits over the stuffed part (SOF to CRC),
the bound of Davis et al. (2007). CAN FD (approximate, documented as such):
the arbitration phase (29 bits + stuffing) at the nominal rate and the data
phase (DLC, data, stuff count, CRC-17/21 with fixed stuff bits, 1 bit in 4) at
the data rate.

One cycle's frames (:func:`cycle_window`): the CMD (the SYNC) and every node's FB must be on
the wire before the controller stops waiting for them (``controller.timing.FEEDBACK_WAIT`` of
the period), or the cycle runs on a prediction only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cableloop.firmware_iface.codec import CMD_ID, codec, fb_id, status_id

__all__ = ["frame_bits", "fd_frame_time", "frame_time", "BusLoad", "cyclic_load", "CycleWindow", "cycle_window"]


def frame_bits(n_bytes: int, stuffing: bool = True) -> int:
    """Worst-case length in bits of a classic standard-id frame with ``n_bytes`` of data;
    ``stuffing=False``: without stuff bits (the shortest the frame can be, whatever its data)."""
    return 47 + 8 * n_bytes + ((34 + 8 * n_bytes - 1) // 4 if stuffing else 0)


def fd_frame_time(n_bytes: int, nominal: int, data: int, stuffing: bool = True) -> float:
    """Approximate worst-case time (s) of a CAN FD standard-id frame with BRS; ``stuffing=False``:
    without the stuff bits that depend on the content (the CRC field's fixed ones stay)."""
    arb = 29 + ((29 - 1) // 4 if stuffing else 0)
    crc = 17 if n_bytes <= 16 else 21
    data_bits = 4 + 8 * n_bytes + 4 + crc
    data_bits += ((4 + 8 * n_bytes) // 4 if stuffing else 0) + math.ceil(crc / 4) + 1
    return arb / nominal + data_bits / data + 12 / nominal  # delimiter, ACK, EOF, IFS at nominal


def frame_time(n_bytes: int, bitrate: int, fd: bool = False, data_bitrate: int = 2_000_000,
               stuffing: bool = True) -> float:
    """Time (s) of one standard-id frame on the bus: classic (:func:`frame_bits` at ``bitrate``) or
    CAN FD with BRS (:func:`fd_frame_time`)."""
    if fd:
        return fd_frame_time(n_bytes, bitrate, data_bitrate, stuffing)
    return frame_bits(n_bytes, stuffing) / bitrate


@dataclass(frozen=True)
class BusLoad:
    load: float  # fraction of bus time
    bits_per_second: float
    frames_per_second: float
    breakdown: dict[str, float]  # per frame kind, fraction of bus time


def cyclic_load(n_nodes: int, rate: float, bitrate: int = 1_000_000, status_period: float = 0.05,
                fd: bool = False, data_bitrate: int = 2_000_000) -> BusLoad:
    """Load of CMD (per cycle) + FBn (per cycle, per node) + STATUSn (per status_period, per node)."""
    c = codec()
    frames = {"CMD": (c.by_id[CMD_ID].length, rate)}
    frames["FB"] = (c.by_id[fb_id(1)].length, rate * n_nodes)
    frames["STATUS"] = (c.by_id[status_id(1)].length, n_nodes / status_period)
    breakdown: dict[str, float] = {}
    total_time, bits, fps = 0.0, 0.0, 0.0
    for name, (nb, per_s) in frames.items():
        t = frame_time(nb, bitrate, fd, data_bitrate)
        breakdown[name] = t * per_s
        total_time += t * per_s
        bits += frame_bits(nb) * per_s
        fps += per_s
    return BusLoad(total_time, bits, fps, breakdown)


@dataclass(frozen=True)
class CycleWindow:
    """Bus time (s) from the start of a cycle's CMD to the end of its last FB."""

    least: float
    """the CMD and the n FB frames back to back without stuff bits: no data makes it shorter"""
    most: float
    """with worst-case stuffing, behind one STATUS frame already on the wire (a frame in
    transmission is not preempted; STATUS has the lowest priority of the cyclic frames)"""


def cycle_window(n_nodes: int, bitrate: int = 1_000_000, fd: bool = False,
                 data_bitrate: int = 2_000_000) -> CycleWindow:
    """The bus time one cycle's CMD and ``n_nodes`` FB frames take. The nodes' own time from the
    CMD to their FB (firmware, controller hardware) comes on top and is not known here."""
    c = codec()
    cmd, fb, status = (c.by_id[i].length for i in (CMD_ID, fb_id(1), status_id(1)))

    def t(nb: int, stuffing: bool) -> float:
        return frame_time(nb, bitrate, fd, data_bitrate, stuffing)

    return CycleWindow(t(cmd, False) + n_nodes * t(fb, False), t(status, True) + t(cmd, True) + n_nodes * t(fb, True))
