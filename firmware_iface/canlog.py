"""CAN logging in candump ``.log`` format (python-can's writer), and replay.

:class:`TapBus` wraps any bus and writes every frame it sends or receives to
a log, so a run's complete traffic (seen from the controller) is replayable
with ``cableloop can replay`` or ``canplayer``. It also counts frames and
their worst-case bits (``busload.frame_bits``), so a run reports the bus load
it actually produced; with ``path=None`` it only counts.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import can

from cableloop.firmware_iface.busload import frame_bits

__all__ = ["TapBus", "read_log"]


class TapBus(can.BusABC):
    """Forwards to ``inner`` and logs both directions to ``path`` (.log, .blf, .asc …)."""

    def __init__(self, inner: can.BusABC, path: str | Path | None, **kwargs: Any) -> None:
        self.inner = inner
        self.writer = can.Logger(str(path)) if path is not None else None
        self.frames = 0
        self.bits = 0
        self.channel_info = f"tap({inner.channel_info})"
        super().__init__(channel=getattr(inner, "channel", None), **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)
        self.frames += 1
        self.bits += frame_bits(len(msg.data))
        if self.writer is None:
            return
        stamped = can.Message(timestamp=msg.timestamp or _now(), arbitration_id=msg.arbitration_id,
                              data=msg.data, is_extended_id=msg.is_extended_id, is_rx=False,
                              channel=msg.channel or "can0", dlc=msg.dlc)
        self.writer(stamped)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg = self.inner.recv(timeout)
        if msg is not None and not msg.is_error_frame:
            self.frames += 1
            self.bits += frame_bits(len(msg.data))
        if msg is not None and self.writer is not None:
            if msg.channel is None:
                msg.channel = "can0"
            self.writer(msg)
        return msg, True

    def set_filters(self, filters: Any = None) -> None:
        self.inner.set_filters(filters)

    def shutdown(self) -> None:
        super().shutdown()
        if self.writer is not None:
            self.writer.stop()


def _now() -> float:
    import time

    return time.time()


def read_log(path: str | Path) -> list[can.Message]:
    return list(can.LogReader(str(path)))
