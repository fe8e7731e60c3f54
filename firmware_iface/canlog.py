"""CAN logging (python-can's writers: candump ``.log``, ``.blf``, ``.asc`` …), and replay.

:class:`TapBus` wraps any bus and logs every frame it sends or receives, so a
run's complete traffic (seen from the controller) is replayable with ``cableloop
can replay`` or ``canplayer``. It also counts frames and their worst-case bits
(``busload.frame_bits``), so a run reports the bus load it actually produced;
with ``path=None`` it only counts.

Writing happens on a thread of its own: the control cycle only appends a copy of
the frame to a queue. A failing disk (full, gone) stops the logging with a
warning (``TapBus.log_error``) and never the run. ``clock`` stamps the frames
(a lockstep HIL passes its simulated clock, so the log's times are the bus's, not
the host's); ``max_bytes`` rotates the file by size (python-can's
``SizedRotatingLogger``: ``run.log``, ``run_#001.log`` …).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

from cableloop.firmware_iface.busload import frame_bits

__all__ = ["TapBus", "read_log"]

log = logging.getLogger(__name__)

_STOP = object()


class TapBus(can.BusABC):
    """Forwards to ``inner``, counts, and logs both directions to ``path``."""

    def __init__(self, inner: can.BusABC, path: str | Path | None, *, clock: Callable[[], float] | None = None,
                 max_bytes: int = 0, **kwargs: Any) -> None:
        self.inner = inner
        self.frames = 0
        self.bits = 0
        self.logged = 0
        self.log_error: str | None = None
        self._clock = clock
        self._q: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        if path is not None:
            try:
                writer = (can.SizedRotatingLogger(str(path), max_bytes=max_bytes) if max_bytes > 0
                          else can.Logger(str(path)))
            except (OSError, ValueError) as e:
                from cableloop.errors import ConfigError

                raise ConfigError(f"--can-log: cannot write {str(path)!r}: {e}") from None
            self._thread = threading.Thread(target=self._write, args=(writer,), name="can-log", daemon=True)
            self._thread.start()
        self.channel_info = f"tap({inner.channel_info})"
        super().__init__(channel=getattr(inner, "channel", None) or "", **kwargs)

    def _stamp(self, msg: can.Message, is_rx: bool) -> can.Message:
        t = self._clock() if self._clock is not None else (msg.timestamp or time.time())
        return can.Message(timestamp=t, arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                           is_extended_id=msg.is_extended_id, is_rx=is_rx, is_error_frame=msg.is_error_frame,
                           is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch,
                           error_state_indicator=msg.error_state_indicator,
                           channel=msg.channel or "can0", dlc=msg.dlc)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)
        self.frames += 1
        self.bits += frame_bits(len(msg.data))
        if self._thread is not None:
            self._q.put(self._stamp(msg, False))

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The inner bus's next frame, counted (and logged). python-can's receive loop is left
        out: its filtering is the inner bus's, and the loop costs a microsecond a frame."""
        return self._recv_internal(timeout)[0]

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg = self.inner.recv(timeout)
        if msg is not None and not msg.is_error_frame:
            self.frames += 1
            self.bits += frame_bits(len(msg.data))
        if msg is not None and self._thread is not None:
            self._q.put(self._stamp(msg, True))
        return msg, True

    BUDGET = 5e-5
    """s of writing per turn before the interpreter lock is handed back: the control thread
    waits for it no longer than that (it would wait up to the 5 ms switch interval)"""

    def _frames(self) -> Any:
        """The queue's items, in turns of at most :attr:`BUDGET`, yielding the lock between."""
        while True:
            yield self._q.get()  # blocks (lock released) while there is nothing to write
            end = time.perf_counter() + self.BUDGET
            while time.perf_counter() < end:
                try:
                    yield self._q.get_nowait()
                except queue.Empty:
                    break
            time.sleep(0)

    def _write(self, writer: Any) -> None:
        """The writer thread: frames from the queue into the file until told to stop."""
        ok = True
        for m in self._frames():
            if m is _STOP:
                break
            if isinstance(m, threading.Event):
                try:
                    f = getattr(writer, "file", None) or getattr(getattr(writer, "writer", None), "file", None)
                    if ok and f is not None:
                        f.flush()
                except (OSError, ValueError) as e:
                    ok = False
                    self.log_error = str(e)
                    log.warning("CAN log stopped (the run goes on): %s", e)
                m.set()
                continue
            if not ok:
                continue
            try:
                writer(m)
                self.logged += 1
            except (OSError, ValueError) as e:
                ok = False
                self.log_error = str(e)
                log.warning("CAN log stopped (the run goes on): %s", e)
        try:
            writer.stop()
        except (OSError, ValueError) as e:
            self.log_error = self.log_error or str(e)
            log.warning("CAN log: closing failed: %s", e)

    def flush_log(self, timeout: float = 10.0) -> None:
        """Wait until every frame queued so far is written (or the log has failed)."""
        done = threading.Event()
        if self._thread is None:
            return
        self._q.put(done)
        done.wait(timeout)

    def log_summary(self, path: str | Path) -> dict[str, Any]:
        """``{path, frames, error}`` of the log once everything queued so far is written."""
        self.flush_log()
        return {"path": str(path), "frames": self.logged, "error": self.log_error}

    def set_filters(self, filters: Any = None) -> None:
        self.inner.set_filters(filters)

    def shutdown(self) -> None:
        super().shutdown()
        if self._thread is not None:
            self._q.put(_STOP)
            self._thread.join(timeout=10.0)
            self._thread = None


def read_log(path: str | Path) -> list[can.Message]:
    """Every frame of a log file python-can reads (.log, .blf, .asc, .trc, .mf4 …)."""
    return list(can.LogReader(str(path)))
