"""In-flight safety: the health monitor and the tension guard (reasons: ``EstopReason``, the wire's).

Health (checked every cycle, any hit → ESTOP frame and safe state):
node in FAULT, a node's feedback missing ``feedback_timeout_cycles`` cycles in
a row, a heartbeat (STATUS) older than ``[can] heartbeat_timeout``, E2E
rejects (CRC, DLC, range, counters) above ``e2e_error_limit`` within the last
``e2e_error_window`` cycles, deadline misses above ``deadline_miss_limit``
within the last ``deadline_miss_window`` cycles, an actuator beyond
``stroke_limit``, bus-off / TX failures (``BusFault``). The two limits are
rates (sliding windows), not lifetime totals: a healthy run of any length on a
machine that misses now and then never adds its way to an e-stop.

Tension guard: the cable forces of Eq. 10 predicted for the commanded
acceleration at the estimated pose. Below ``tension_margin`` for
``guard_cycles`` cycles in a row the guard slows
the trajectory's time scale ``s`` (``τ̇ = s``) at ``guard_decel`` per second
and latches: the plan runs down smoothly to a stop and the run ends holding
position, with the reason reported. It never speeds back up on its own.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from cableloop.firmware_iface.states import EstopReason

__all__ = ["EstopReason", "TensionGuard", "SafetyStop", "WindowCount", "CONTROLLED", "stop_category"]

CONTROLLED = frozenset({EstopReason.TRACKING, EstopReason.INNOVATION, EstopReason.DEADLINE_MISSES,
                        EstopReason.E2E_ERRORS, EstopReason.SESSION})
"""Reasons that leave the controller in charge (IEC 60204-1 stop category 1: a controlled
deceleration, then the safe state). Every other reason is category 0 (the ESTOP frame at
once): the controller has lost a node, its feedback, the bus or a credible estimate, and
the nodes' own safe state takes over."""


def stop_category(reason: EstopReason) -> int:
    """1: decelerate under control, then ESTOP; 0: ESTOP at once."""
    return 1 if reason in CONTROLLED else 0


class SafetyStop(Exception):
    """Raised inside a cycle when the loop must e-stop; carries the reason."""

    def __init__(self, reason: EstopReason, detail: str, category: int | None = None) -> None:
        """``category``: the reason's own (:func:`stop_category`) unless the controller knows it
        cannot drive the stop (0)."""
        super().__init__(f"{reason.name.lower()}: {detail}")
        self.reason = reason
        self.detail = detail
        self.category = stop_category(reason) if category is None else category
        self.controlled = False
        """the controller ran the plan down to rest before the ESTOP (category 1 carried out)"""
        self.overtook: EstopReason | None = None
        """the reason of the controlled stop under way when this stop cut it short, if one was"""


@dataclass
class TensionGuard:
    """Time scale ``s`` in [0, 1] of the plan, lowered when predicted tension is short."""

    margin: float  # N
    decel: float = 2.0  # 1/s: s goes 1 → 0 in 0.5 s
    persist: int = 3  # cycles in a row below the margin before it acts (one noisy cycle is not a trend)
    s: float = 1.0
    _below: int = 0
    sdot: float = 0.0
    tripped_at: float | None = None  # plan time τ when it first acted
    min_predicted: float = float("inf")

    def update(self, predicted_min_tension: float, dt: float, tau: float, sdot: float | None = None) -> None:
        """One cycle: trip on ``persist`` short cycles; once tripped, ``s`` falls at ``sdot``
        (1/s, ≤ 0: the rate the controller found Eq. 10 allows) or at ``decel``."""
        self.min_predicted = min(self.min_predicted, predicted_min_tension)
        self._below = self._below + 1 if predicted_min_tension < self.margin else 0
        if self._below >= self.persist and self.tripped_at is None:
            self.tripped_at = tau
        if self.tripped_at is not None:
            rate = self.decel if sdot is None else -sdot
            s_new = max(0.0, self.s - rate * dt)
            self.sdot = (s_new - self.s) / dt
            self.s = s_new
        else:
            self.sdot = 0.0

    def trip(self, tau: float) -> None:
        """Start the run-down now (a stop request, the end of the run, a category-1 stop)."""
        if self.tripped_at is None:
            self.tripped_at = tau

    @property
    def stopped(self) -> bool:
        return self.tripped_at is not None and self.s == 0.0


@dataclass
class WindowCount:
    """Events counted over the last ``window`` cycles: ``add(cycle, n)``, then
    ``expire(cycle)`` returns the count of cycles ``cycle - window + 1 .. cycle``."""

    window: int
    count: int = 0
    _events: deque[tuple[int, int]] = field(default_factory=deque)  # (cycle, n), oldest first

    def add(self, cycle: int, n: int = 1) -> None:
        if n:
            self._events.append((cycle, n))
            self.count += n

    def expire(self, cycle: int) -> int:
        ev, oldest = self._events, cycle - self.window
        while ev and ev[0][0] <= oldest:
            self.count -= ev.popleft()[1]
        return self.count
