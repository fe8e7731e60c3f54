"""Asking each newly heard robot for its ``config`` queryable, off the zenoh callback thread.

The dashboard and the Foxglove bridge both draw the pulleys from a robot's config; both hear of
a robot in a subscriber callback, where a blocking ``get`` must not run. One worker thread takes
the names from a bounded queue (a flood of new names drops asks, never blocks) and hands each
answer, bounded by :func:`telemetry.guard.decode_untrusted`, to ``on_config``.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from typing import Any

from cableloop.telemetry.guard import decode_untrusted
from cableloop.telemetry.schema import PREFIX

__all__ = ["ConfigAsker"]

log = logging.getLogger(__name__)


class ConfigAsker:
    """``ask(robot)`` from any thread; ``on_config(robot, msg)`` runs on the worker."""

    def __init__(self, session: Any, on_config: Callable[[str, dict[str, Any]], None], stop: threading.Event,
                 max_pending: int, timeout: float = 2.0) -> None:
        self.session, self.on_config, self.stop, self.timeout = session, on_config, stop, timeout
        self._asks: queue.Queue[str] = queue.Queue(maxsize=max_pending)
        self._thread = threading.Thread(target=self._work, name="config-asker", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def join(self, timeout: float = 1.0) -> None:
        self._thread.join(timeout=timeout)

    def ask(self, robot: str) -> None:
        try:
            self._asks.put_nowait(robot)
        except queue.Full:
            pass

    def _work(self) -> None:
        while not self.stop.is_set():
            try:
                robot = self._asks.get(timeout=0.2)
            except queue.Empty:
                continue
            try:
                for rep in self.session.get(f"{PREFIX}/{robot}/config", timeout=self.timeout):
                    if rep.ok is not None:
                        self.on_config(robot, decode_untrusted(rep.ok.payload.to_bytes()))
            except Exception as e:  # a robot without a queryable (a bare simulator): no workspace drawn
                log.info("no config from %s: %s", robot, e)
