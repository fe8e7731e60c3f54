"""Bus load of the cyclic traffic, from the DBC, with worst-case bit stuffing.

Classic CAN, 11-bit id, ``n`` data bytes: ``47 + 8n`` bits (SOF … IFS) plus
at most ``⌊(34 + 8n - 1)/4⌋`` stuff bits over the stuffed part (SOF to CRC),
the bound of Davis et al. (2007). CAN FD (approximate, documented as such):
the arbitration phase (29 bits + stuffing) at the nominal rate and the data
phase (DLC, data, stuff count, CRC-17/21 with fixed stuff bits, 1 bit in 4) at
the data rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cableloop.firmware_iface.codec import CMD_ID, codec, fb_id, status_id

__all__ = ["frame_bits", "fd_frame_time", "BusLoad", "cyclic_load"]


def frame_bits(n_bytes: int) -> int:
    """Worst-case length in bits of a classic standard-id frame with ``n_bytes`` of data."""
    return 47 + 8 * n_bytes + (34 + 8 * n_bytes - 1) // 4


def fd_frame_time(n_bytes: int, nominal: int, data: int) -> float:
    """Approximate worst-case time (s) of a CAN FD standard-id frame with BRS."""
    arb = 29 + (29 - 1) // 4
    crc = 17 if n_bytes <= 16 else 21
    data_bits = 4 + 8 * n_bytes + 4 + crc
    data_bits += (4 + 8 * n_bytes) // 4 + math.ceil(crc / 4) + 1
    return arb / nominal + data_bits / data + 12 / nominal  # delimiter, ACK, EOF, IFS at nominal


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
        t = fd_frame_time(nb, bitrate, data_bitrate) if fd else frame_bits(nb) / bitrate
        breakdown[name] = t * per_s
        total_time += t * per_s
        bits += frame_bits(nb) * per_s
        fps += per_s
    return BusLoad(total_time, bits, fps, breakdown)
