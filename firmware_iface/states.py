"""The actuator node's state machine: the one table that firmware, the
simulator's virtual nodes and PROTOCOL.md all follow.

States (``State`` signal of STATUSn): BOOT → READY ⇄ ENABLED, any → FAULT.
Only ENABLED applies force commands; every other state holds the actuator in
its safe state (a braking profile to rest, then position hold: PROTOCOL.md, Safe state).
"""

from __future__ import annotations

import enum

__all__ = ["State", "Fault", "Event", "Mode", "EstopReason", "TRANSITIONS", "next_state", "SAFE_STATES",
           "transition_table_md"]


class State(enum.IntEnum):
    BOOT = 0
    READY = 1
    ENABLED = 2
    FAULT = 3


class Mode(enum.IntEnum):
    """``ModeN`` of the CMD frame."""

    DISABLED = 0
    FORCE = 1
    HOLD = 2


class EstopReason(enum.IntEnum):
    """``Reason`` signal of the ESTOP frame (4 bits)."""

    OPERATOR = 0
    NODE_FAULT = 1
    FEEDBACK_TIMEOUT = 2
    E2E_ERRORS = 3
    DEADLINE_MISSES = 4
    HEARTBEAT = 5
    BUS_FAULT = 6
    STROKE = 7
    ESTIMATE = 8
    INTERRUPTED = 9
    NODE_STATE = 10
    """a node left ENABLED without being told to (rebooted, disabled by someone else)"""
    TRACKING = 11
    """the estimate stayed further from the plan than ``tracking_limit``"""
    INNOVATION = 12
    """a node's readings failed the estimator's innovation gate ``innovation_cycles`` cycles in a row"""
    SESSION = 13
    """an unexpected error inside the controller's session"""


class Fault(enum.IntEnum):
    NONE = 0
    OVER_FORCE = 1
    STROKE_LIMIT = 2
    COMMAND_TIMEOUT = 3
    SENSOR_FAULT = 4
    BUS_ERROR = 5
    ESTOP = 6
    E2E = 7


class Event(enum.Enum):
    BOOTED = "booted"  # self-test passed
    ENABLE = "enable"  # NODE_CTRL Command=1
    DISABLE = "disable"  # NODE_CTRL Command=2
    CLEAR_FAULT = "clear_fault"  # NODE_CTRL Command=3, fault cause gone
    FAULT = "fault"  # any Fault: over-force, stroke, watchdog, sensor, bus, e2e
    ESTOP = "estop"  # ESTOP frame


# (state, event) -> next state. Pairs not listed leave the state unchanged.
TRANSITIONS: dict[tuple[State, Event], State] = {
    (State.BOOT, Event.BOOTED): State.READY,
    (State.BOOT, Event.FAULT): State.FAULT,
    (State.BOOT, Event.ESTOP): State.FAULT,
    (State.READY, Event.ENABLE): State.ENABLED,
    (State.READY, Event.FAULT): State.FAULT,
    (State.READY, Event.ESTOP): State.FAULT,
    (State.ENABLED, Event.DISABLE): State.READY,
    (State.ENABLED, Event.FAULT): State.FAULT,
    (State.ENABLED, Event.ESTOP): State.FAULT,
    (State.FAULT, Event.CLEAR_FAULT): State.READY,
}

SAFE_STATES = frozenset({State.BOOT, State.READY, State.FAULT})
"""States in which the actuator is in its safe state (brakes to rest, then holds position)."""


def next_state(state: State, event: Event) -> State:
    return TRANSITIONS.get((state, event), state)


def transition_table_md() -> str:
    """The table as Markdown (PROTOCOL.md embeds this; a test keeps them equal)."""
    rows = ["| state | event | next state |", "|---|---|---|"]
    rows += [f"| {s.name} | {e.value} | {n.name} |" for (s, e), n in TRANSITIONS.items()]
    return "\n".join(rows)
