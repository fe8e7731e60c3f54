"""python-can's in-process ``virtual`` bus, without its per-frame deep copy.

``can.interfaces.virtual.VirtualBus.send`` deep-copies every frame for every
receiver and queues it through a locking ``queue.Queue``: tens of µs per
frame, which is most of a lockstep HIL cycle (four frames per
millisecond). :class:`LeanVirtualBus` is the same bus (same channel registry:
it talks to stock ``VirtualBus`` instances on the same channel) with

- a shallow copy per receiver (``Message`` fields are immutable values; the
  payload is copied into a fresh ``bytearray``), its slots set directly
  (``Message.__init__`` with its keyword arguments costs four times as much), and
- an unbounded C ``queue.SimpleQueue`` as its own receive queue,
- ``recv`` straight from that queue when no filters are set (no per-frame log call).

``scripts/bench_sim.py`` prints both buses side by side.
"""

from __future__ import annotations

import queue
import time
from typing import Any

from can import CanOperationError, Message
from can.interfaces.virtual import VirtualBus, channels_lock

__all__ = ["LeanVirtualBus", "received_copy"]

_new = Message.__new__


def received_copy(msg: Message, timestamp: float, channel: Any, is_rx: bool) -> Message:
    """The frame as a receiver sees it: ``Message(...)`` of every field of ``msg`` with this
    ``timestamp``, ``channel`` and ``is_rx``, and a fresh ``bytearray`` payload."""
    c = _new(Message)
    c.timestamp = timestamp
    c.arbitration_id = msg.arbitration_id
    c.is_extended_id = msg.is_extended_id
    c.is_remote_frame = msg.is_remote_frame
    c.is_error_frame = msg.is_error_frame
    c.channel = channel
    c.dlc = msg.dlc
    c.data = bytearray(msg.data)
    c.is_fd = msg.is_fd
    c.is_rx = is_rx
    c.bitrate_switch = msg.bitrate_switch
    c.error_state_indicator = msg.error_state_indicator
    return c


class LeanVirtualBus(VirtualBus):
    """A ``virtual`` bus channel with cheap frame copies; see the module docstring."""

    def __init__(self, channel: Any = None, receive_own_messages: bool = False, **kwargs: Any) -> None:
        super().__init__(channel=channel, receive_own_messages=receive_own_messages, **kwargs)
        with channels_lock:
            lean: queue.SimpleQueue[Message] = queue.SimpleQueue()
            self.channel[self.channel.index(self.queue)] = lean  # type: ignore[call-overload]
            self.queue = lean  # type: ignore[assignment]

    def recv(self, timeout: float | None = None) -> Message | None:
        """``BusABC.recv`` without its per-frame logging call and filter loop when no
        filters are set (with filters: the stock path, unchanged)."""
        if self._filters:
            return super().recv(timeout)
        if not self._open:
            self._check_if_open()  # raises CanOperationError
        try:
            if timeout == 0:
                return self.queue.get_nowait()
            return self.queue.get(block=True, timeout=timeout)
        except queue.Empty:
            return None

    def _recv_internal(self, timeout: float | None) -> tuple[Message | None, bool]:
        self._check_if_open()
        done = not self._filters  # no filters: tell BusABC.recv not to run its (empty) filter check
        try:
            if timeout == 0:
                return self.queue.get_nowait(), done
            return self.queue.get(block=True, timeout=timeout), done
        except queue.Empty:
            return None, False

    def send(self, msg: Message, timeout: float | None = None) -> None:
        self._check_if_open()
        ts = msg.timestamp if self.preserve_timestamps else time.time()
        all_sent = True
        for q in self.channel:
            if q is self.queue and not self.receive_own_messages:
                continue
            copy = received_copy(msg, ts, self.channel_id, q is not self.queue)
            try:
                q.put(copy, block=True, timeout=timeout)
            except queue.Full:  # a stock VirtualBus receiver with a bounded queue
                all_sent = False
        if not all_sent:
            raise CanOperationError("Could not send message to one or more recipients")
