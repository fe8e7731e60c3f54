"""Controller side of the protocol on any ``can.BusABC``.

:class:`BusMaster` sends CMD/NODE_CTRL/ESTOP, collects FBn and STATUSn with a
timeout on every wait, checks E2E (CRC, counters) per node, and watches each
node's heartbeat. Bus trouble is surfaced, never swallowed: error frames and
failed sends (TX queue full, ``ENOBUFS``, bus-off) are counted and raise
:class:`BusFault` when more than ``bus_error_limit`` of either kind fall within
``bus_error_window`` seconds (a rate, like the controller's other limits: a long healthy
run never adds harmless errors up to a stop; bus-off is a fault at once).
"""

from __future__ import annotations

import errno
import logging
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import can

from cableloop.firmware_iface.bus import EchoSource
from cableloop.firmware_iface.codec import (
    CMD_ID,
    ESTOP_ID,
    FB_BASE,
    NODE_CTRL_ID,
    STATUS_BASE,
    FrameError,
    RejectCounter,
)
from cableloop.firmware_iface.e2e import REJECTS_MODULO, CounterCheck
from cableloop.firmware_iface.frames import (
    CTRL_CLEAR_FAULT,
    CTRL_DISABLE,
    CTRL_ENABLE,
    Feedback,
    Status,
    make_cmd,
    make_estop,
    make_node_ctrl,
    parse,
)
from cableloop.firmware_iface.states import Fault, Mode, State

__all__ = ["BusFault", "NodeView", "BusMaster"]

log = logging.getLogger(__name__)


CAN_ERR_CRTL = 0x004  # controller problems, details in data[1]
CAN_ERR_BUSOFF = 0x040
CAN_ERR_CRTL_PASSIVE = 0x30  # RX or TX error-passive


class BusFault(can.CanError):
    """The bus cannot be trusted any more (bus-off, errors above the limit)."""


@dataclass
class NodeView:
    """What the controller knows of one node."""

    node: int
    state: State = State.BOOT
    fault: Fault = Fault.NONE
    force: float = 0.0
    velocity: float = 0.0
    node_rejects: int = 0  # E2E rejects the node reported (STATUS Rejects) since the master first heard it
    rejects_field: int | None = None  # the last STATUS Rejects (mod 256); None: no STATUS yet
    last_status: float | None = None
    claimed_state: State | None = None
    """the state of a STATUS refused for its counter alone (CRC valid) that differs from ``state``:
    a node that restarted (its counters restart too) says so before its counter is trusted again"""
    last_feedback: float | None = None
    feedback: Feedback | None = None
    feedback_cycle: int = -1  # cycle number of the CMD this feedback answers
    feedback_index: int | None = None  # the same, for the last accepted FB (None: none yet)
    anchored_cycle: int = -1  # cycle in which feedback_index was last anchored (not unwrapped)
    suspect: bool = False  # feedback_index not confirmed since the last anchor: nothing is current
    rx_cycle: int = -1  # cycle in which FBs were last read, and how many
    rx_count: int = 0
    prev_rx_count: int = 0  # FBs read in the cycle before rx_cycle
    fb_counter: CounterCheck = field(default_factory=CounterCheck)
    st_counter: CounterCheck = field(default_factory=CounterCheck)


class BusMaster:
    """Protocol master for nodes ``node_ids`` on ``bus`` (not owned: the caller closes it)."""

    def __init__(self, bus: can.BusABC, node_ids: Sequence[int], heartbeat_timeout: float = 0.25,
                 clock: Callable[[], float] = time.monotonic, bus_error_limit: int = 10,
                 bus_error_window: float = 1.0, *,
                 echoes: EchoSource | None = None, kernel_filters: bool = False, fd: bool = False) -> None:
        """``echoes``: where our own frames come back with their time stamps (SYNC timing);
        ``kernel_filters``: install id filters on ``bus`` (they reach the kernel, so error
        frames still arrive: SocketCAN); ``fd``: send CAN FD frames (with bit-rate switch)."""
        self.bus = bus
        self.fd = fd
        self.nodes = {i: NodeView(i) for i in node_ids}
        self.heartbeat_timeout = heartbeat_timeout
        self.clock = clock
        self.bus_error_limit = bus_error_limit
        self.bus_error_window = bus_error_window
        self._recent_errors: deque[float] = deque()  # clock() of the error frames within the window
        self._recent_tx: deque[float] = deque()  # and of the failed sends
        self.rejects = RejectCounter()
        self.node_e2e = 0  # all nodes' node_rejects: frames of the controller's the nodes refused
        self.bus_errors = 0
        self.tx_failures = 0
        self.late_feedback = 0
        self.error_passive = False
        self.cycle = 0
        self.command_gap_max = 0.0
        """s: the longest time from the enable (of all nodes) to a CMD, between two CMDs, or from
        the last CMD to an ESTOP, until the disable, on ``clock``: what the nodes' watchdogs
        (``[can] command_timeout``) measure of this controller"""
        self._last_command: float | None = None
        # (cycle, time stamp) of the last CMD of ours the bus reported back (a bus opened with
        # own_echoes: Link.echoes): the kernel's instant it went out (udp_multicast:
        # delivered to the nodes' sockets; SocketCAN on hardware: on the wire), on the frames'
        # clock (time.time())
        self.sync_echo: tuple[int, float] | None = None
        self.own_echoes = 0
        self._cmd_counter = 0
        self._ctrl_counter = 0
        self._estop_counter = 0
        # + our own ids: their echoes, where the bus gives them, are consumed (OwnEchoFilter)
        ids = [FB_BASE + i for i in node_ids] + [STATUS_BASE + i for i in node_ids] + [CMD_ID, NODE_CTRL_ID, ESTOP_ID]
        if echoes is not None:
            echoes.subscribe(self._own_echo)
        # Kernel-side filtering only: there error frames bypass the id filters; python-can's
        # software filters elsewhere would drop them. Wrappers (TapBus, OwnEchoFilter) pass
        # the filters down to the bus beneath.
        if kernel_filters:
            bus.set_filters([{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids])

    def _over_rate(self, recent: deque[float]) -> bool:
        """Add one event now; True if more than ``bus_error_limit`` lie within the window."""
        now = self.clock()
        recent.append(now)
        while recent and recent[0] <= now - self.bus_error_window:
            recent.popleft()
        return len(recent) > self.bus_error_limit

    # ------------------------------------------------------------------ send
    def _send(self, msg: can.Message) -> None:
        if self.fd:
            msg.is_fd = msg.bitrate_switch = True
        try:
            self.bus.send(msg, timeout=0.005)
        except can.CanError as e:
            self.tx_failures += 1
            code = getattr(e, "error_code", None)
            kind = "TX queue full (ENOBUFS)" if code == errno.ENOBUFS else str(e)
            log.warning("CAN send failed: %s", kind)
            if self._over_rate(self._recent_tx):
                raise BusFault(f"{len(self._recent_tx)} failed sends within {self.bus_error_window:g} s "
                               f"(limit {self.bus_error_limit}), last: {kind}") from e

    def send_command(self, modes: Sequence[int], forces: Sequence[float]) -> None:
        """One CMD for all nodes (index = node id - 1): the cycle's SYNC."""
        self._cmd_counter = (self._cmd_counter + 1) & 0xF
        self.cycle += 1
        self._send(make_cmd(self._cmd_counter, modes, forces))
        self._command_sent()

    def _command_sent(self) -> None:
        now = self.clock()
        if self._last_command is not None and now - self._last_command > self.command_gap_max:
            self.command_gap_max = now - self._last_command
        self._last_command = now

    def send_ctrl(self, command: int, node: int = 0) -> None:
        self._ctrl_counter = (self._ctrl_counter + 1) & 0xF
        self._send(make_node_ctrl(self._ctrl_counter, command, node))

    def enable(self, node: int = 0) -> None:
        self.send_ctrl(CTRL_ENABLE, node)
        if node == 0:  # the nodes' watchdogs run from here
            self._last_command = self.clock()

    def disable(self, node: int = 0) -> None:
        self.send_ctrl(CTRL_DISABLE, node)
        if node == 0:  # READY: no watchdog runs
            self._last_command = None

    def clear_fault(self, node: int = 0) -> None:
        self.send_ctrl(CTRL_CLEAR_FAULT, node)

    def estop(self, reason: int = 0, repeats: int = 3) -> None:
        """ESTOP (highest priority id), sent ``repeats`` times so one lost frame does not matter."""
        if self._last_command is not None:
            self._command_sent()  # the silence that ends here counts (a stall that stopped the run)
        for _ in range(repeats):
            self._estop_counter = (self._estop_counter + 1) & 0xF
            try:
                msg = make_estop(self._estop_counter, reason)
                if self.fd:
                    msg.is_fd = msg.bitrate_switch = True
                self.bus.send(msg, timeout=0.005)
            except can.CanError as e:  # keep trying the others; the nodes' watchdogs are the backstop
                log.error("ESTOP send failed: %s", e)

    # --------------------------------------------------------------- receive
    def _own_echo(self, msg: can.Message) -> None:
        """One of our frames back from the bus (``Link.echoes``): the CMD of this
        cycle (its counter) gives the instant the SYNC went out."""
        self.own_echoes += 1
        if (msg.arbitration_id == CMD_ID and len(msg.data) >= 2 and msg.timestamp
                and msg.data[1] & 0xF == self._cmd_counter):
            self.sync_echo = (self.cycle, msg.timestamp)

    def handle(self, msg: can.Message) -> None:
        """Account one received frame (feedback, status or reject)."""
        now = self.clock()
        if msg.is_error_frame:
            self.bus_errors += 1
            self.rejects["error_frame"] += 1
            cls = msg.arbitration_id  # SocketCAN error class (linux/can/error.h)
            if cls & CAN_ERR_BUSOFF:
                raise BusFault("controller is bus-off")
            if cls & CAN_ERR_CRTL and len(msg.data) > 1 and msg.data[1] & CAN_ERR_CRTL_PASSIVE:
                self.error_passive = True
                log.warning("CAN controller error-passive (data[1]=0x%02X)", msg.data[1])
            if self._over_rate(self._recent_errors):
                raise BusFault(f"{len(self._recent_errors)} CAN error frames within {self.bus_error_window:g} s "
                               f"(limit {self.bus_error_limit})")
            return
        if msg.arbitration_id in (CMD_ID, NODE_CTRL_ID, ESTOP_ID):
            return  # our own frames echoed (receive_own_messages, udp_multicast's loopback)
        try:
            frame = parse(msg)
        except FrameError as e:
            self.rejects[e.reason] += 1
            return
        view = self.nodes.get(getattr(frame, "node", -1))
        if view is None:
            self.rejects["unknown_id"] += 1
            return
        if isinstance(frame, Feedback):
            bad = view.fb_counter.check(frame.counter)
            if bad:
                self.rejects[bad] += 1
                return
            view.feedback, view.last_feedback = frame, now
            k = self.cycle
            if view.rx_cycle != k:
                view.prev_rx_count = view.rx_count if view.rx_cycle == k - 1 else 0
                view.rx_cycle, view.rx_count = k, 0
            view.rx_count += 1
            idx = view.feedback_index = self._answers(view, frame.counter)
            if (view.suspect and idx == k and view.rx_count == 1 and view.prev_rx_count <= 1
                    and view.anchored_cycle != k):
                view.suspect = False  # answering one SYNC per cycle, promptly: the index holds
            view.feedback_cycle = -1 if view.suspect else idx
            if view.feedback_cycle != self.cycle:
                self.late_feedback += 1  # answers an older SYNC: valid, but not this cycle's sample
        elif isinstance(frame, Status):
            bad = view.st_counter.check(frame.counter)
            if bad:
                self.rejects[bad] += 1
                if frame.state is not view.state:
                    view.claimed_state = frame.state
                return
            view.claimed_state = None
            if view.rejects_field is not None and frame.state is State.ENABLED and view.state is State.ENABLED:
                new = (frame.rejects - view.rejects_field) % REJECTS_MODULO  # the field wraps
                view.node_rejects += new
                self.node_e2e += new
            # otherwise a baseline: the first STATUS, or around enable, disable, a fault or a
            # reboot (whose count restarts at 0: never a spurious jump of 255)
            view.rejects_field = frame.rejects
            view.state, view.fault, view.force = frame.state, frame.fault, frame.force
            view.velocity, view.last_status = frame.velocity, now

    def _answers(self, view: NodeView, counter: int) -> int:
        """The cycle number of the SYNC an accepted FB answers.

        FBn echoes the 4-bit Counter of its SYNC, so the counter alone aliases every 16
        cycles: behind a backlog (a node or adapter that held 16+ answers back, then sent
        them in a burst) the FB of SYNC k-16 carries SYNC k's counter, and taking it as
        current kept the loop 16 cycles behind for good (one frame read per cycle). A node
        answers each SYNC at most once and in order, after it was sent: the FB answers the
        one SYNC with its counter after the node's last accepted FB (or from the first SYNC),
        if at most 16 SYNCs went out since. Otherwise (a silence or backlog of 16+ cycles)
        it is anchored at the newest SYNC with that counter (right for a node that was silent,
        too new by 16s for the head of a burst) and the node is *suspect*: none of its FBs
        is current until one answers the current SYNC as the only FB of its cycle, after a
        cycle in which at most one of its FBs was read (a node answering promptly again, not
        a backlog draining: inside a burst the answer 16 SYNCs old carries the current
        counter), and not in the anchor's own cycle. A later FB that would answer a SYNC not
        sent yet shows the anchor was too new: it is lowered by 16s. While a node is suspect
        ``collect`` finds nothing current and reads its backlog through. Not decidable
        from 4 bits: a node answering every SYNC with a constant delay of 16+ cycles looks
        like a prompt one (the node's watchdog and the estimator's credibility check are
        what remain against it)."""
        k = self.cycle
        lo = 1 if view.feedback_index is None else view.feedback_index + 1  # the oldest it can answer
        if k - lo >= 16:  # more than one SYNC since lo has this counter
            view.anchored_cycle, view.suspect = k, True
            return k - (k - counter) % 16
        idx = lo + (counter - lo) % 16
        while idx > k:
            idx -= 16
            view.suspect = True
        return idx

    def collect(self, deadline: float) -> bool:
        """Receive until every node answered the current cycle or ``deadline`` (clock time).
        True if all feedback of this cycle arrived. Past the deadline what is queued already is
        still read: answers that came while this process was not running are this cycle's
        (their counter says so), only the wait for more ends."""
        while True:
            if all(v.feedback_cycle == self.cycle for v in self.nodes.values()):
                return True
            remaining = deadline - self.clock()
            if remaining <= 0:
                self.drain()
                return all(v.feedback_cycle == self.cycle for v in self.nodes.values())
            msg = self.bus.recv(timeout=remaining)
            if msg is None:
                return all(v.feedback_cycle == self.cycle for v in self.nodes.values())
            self.handle(msg)

    def drain(self) -> None:
        """Handle whatever is already queued, without waiting."""
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            self.handle(msg)

    def ctrl_until(self, command: int, node: int, predicate: Callable[[], bool], timeout: float,
                   every: float = 0.05) -> int:
        """Send NODE_CTRL ``command`` to ``node`` (0: all) every ``every`` s until ``predicate()``
        or ``timeout`` (s); returns how many were sent. A lost frame, or one a node refuses for
        its counter (a node that heard another controller before: it takes a new sequence
        after three refusals, PROTOCOL.md), is followed by the next; never more than
        ``timeout / every + 1`` frames."""
        end = self.clock() + timeout
        sent = 0
        while not predicate():
            if self.clock() >= end:
                break
            self.send_ctrl(command, node)
            sent += 1
            try:
                self.wait_for(predicate, min(every, max(0.0, end - self.clock())), "nodes")
            except TimeoutError:
                pass
        return sent

    def wait_for(self, predicate: Callable[[], bool], timeout: float, what: str) -> None:
        """Receive until ``predicate()``; raises TimeoutError naming ``what``."""
        end = self.clock() + timeout
        while not predicate():
            remaining = end - self.clock()
            if remaining <= 0:
                raise TimeoutError(f"timed out after {timeout:g} s waiting for {what}")
            msg = self.bus.recv(timeout=min(remaining, 0.01))
            if msg is not None:
                self.handle(msg)

    # ---------------------------------------------------------------- health
    def stale_nodes(self) -> list[int]:
        """Nodes whose heartbeat (STATUS) is older than ``heartbeat_timeout``."""
        now = self.clock()
        return [i for i, v in self.nodes.items()
                if v.last_status is None or now - v.last_status > self.heartbeat_timeout]

    def all_in(self, state: State) -> bool:
        return all(v.state is state for v in self.nodes.values())

    def faults(self) -> dict[int, Fault]:
        return {i: v.fault for i, v in self.nodes.items() if v.state is State.FAULT}

    def modes(self, mode: Mode) -> list[Mode]:
        """A mode per CMD slot: ``mode`` for our nodes, DISABLED elsewhere."""
        return [mode if (i + 1) in self.nodes else Mode.DISABLED for i in range(3)]
