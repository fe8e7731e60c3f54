"""Publishing that never blocks the control loop.

The loop side (:meth:`Telemetry.on_cycle`, :meth:`on_timing`, :meth:`truth_tap`,
:meth:`event`) only appends a snapshot or a tuple of references to a bounded deque (O(1),
no encoding, no I/O); when the deque is full the oldest sample is dropped and
counted. A worker thread encodes (JSON) and puts with zenoh's
``CongestionControl.DROP``, so a slow or stalled subscriber, a dead link or no
network at all can only cost dropped telemetry, never a late cycle.
Decimation to ``state_rate`` / ``timing_rate`` happens on the loop side (the
controller calls its observers every :attr:`Telemetry.every_state` cycles), so
at 1 kHz only one cycle in ten pays even the append.

Queries (``status``, ``config``) wait in a ring buffer inside zenoh (``QUERY_RING`` each,
no Python runs when one arrives); the worker takes them at most ``QUERY_RATE`` per second
(:class:`ReplyGate`) and answers from bytes encoded once (``status`` again after it changed,
when next asked for). A query flood therefore costs the control loop's interpreter nothing: the
queries over the rate are overwritten in the ring and end unanswered.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

from cableloop.config import TelemetrySection
from cableloop.telemetry.schema import encode, key, message
from cableloop.telemetry.session import open_session

if TYPE_CHECKING:
    from cableloop.controller.loop import CycleSnapshot

__all__ = ["Telemetry", "ReplyGate", "QUERY_RATE", "QUERY_RING", "SUMMARY_KEYS", "run_summary"]

log = logging.getLogger(__name__)

QUERY_RATE = 100.0
"""answers per second per queryable (a dashboard asks once per page; a flood gets this many)"""
QUERY_RING = 32
"""queries held per queryable until the worker takes them (the newest; older ones end unanswered)"""


SUMMARY_KEYS = ("completed", "interrupted", "estop", "node_states", "node_faults", "tracking_rms", "tracking_rms_rel",
                "tracking_max", "estimator_rms", "min_tension", "min_predicted_tension", "slack_events",
                "deadline_misses", "cycles", "simulated_s", "wall_s", "real_time_factor", "mode")
"""the run summary's entries the ``summary`` event carries (the whole summary is the command's ``--json``)"""


def run_summary(s: Mapping[str, Any]) -> dict[str, Any]:
    """The ``summary`` event's info: :data:`SUMMARY_KEYS` of a run's summary (``estop`` without its
    long detail cut)."""
    return {k: s[k] for k in SUMMARY_KEYS if k in s}


class ReplyGate:
    """Token bucket: ``take()`` is True at most ``rate`` times per second on average, ``burst`` at once."""

    def __init__(self, rate: float = QUERY_RATE, burst: float = 20.0, clock: Any = time.monotonic) -> None:
        self.rate, self.burst, self.clock = rate, burst, clock
        self._tokens, self._last = burst, clock()

    def take(self) -> bool:
        now = self.clock()
        self._tokens = min(self.burst, self._tokens + (now - self._last) * self.rate)
        self._last = now
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        return False

    def give_back(self) -> None:
        """Return the token of a ``take()`` that found nothing to answer."""
        self._tokens = min(self.burst, self._tokens + 1.0)


class Telemetry:
    """Telemetry of one robot: ``role`` = ``controller``, ``sim`` or ``hil`` (both, one session)."""

    def __init__(self, sec: TelemetrySection, *, role: str = "controller", rate: float,
                 node_ids: Sequence[int], tension_margin: float, heartbeat_timeout: float,
                 config: Mapping[str, Any] | None = None) -> None:
        """``rate``: samples offered per second (Hz; decimated to ``sec``'s rates);
        ``node_ids``: the nodes published; ``tension_margin`` (N) goes with every cables
        sample; a node is alive while its STATUS is younger than ``heartbeat_timeout`` (s);
        ``config``: the ``config`` queryable's payload."""
        self.sec, self.role = sec, role
        self.node_ids, self.margin, self.heartbeat_timeout = tuple(node_ids), tension_margin, heartbeat_timeout
        self.config = dict(config or {})
        self.robot = sec.robot
        self.every_state = max(1, int(round(rate / sec.state_rate)))
        """cycles between two state samples"""
        self.every_timing = max(1, int(round(rate / sec.timing_rate)))
        """cycles between two timing samples"""
        self._q: deque[tuple[str, float, Any, float]] = deque(maxlen=sec.queue)
        """(kind, controller time, payload, wall time of the sample)"""
        self.dropped = 0
        self.published = 0
        self._n_truth = 0
        self._status: dict[str, Any] = {"role": role, "cycles": 0}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._session: Any = None
        self._pubs: dict[str, Any] = {}
        self._decl: list[Any] = []
        self._node_tokens: dict[int, Any] = {}
        self._gates = {"status": ReplyGate(), "config": ReplyGate()}
        self._queryables: dict[str, Any] = {}
        self._status_reply = b""
        self._status_dirty = True  # _status changed since _status_reply was encoded
        self._cfg_reply = b""
        self._enc: Any = None
        self.queries_answered = 0

    # ------------------------------------------------------------- lifecycle
    def __enter__(self) -> Telemetry:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def start(self) -> None:
        import zenoh

        self._session = open_session(self.sec)
        s = self._session
        enc, drop = zenoh.Encoding.APPLICATION_JSON, zenoh.CongestionControl.DROP

        def pub(k: str) -> Any:
            return s.declare_publisher(k, encoding=enc, congestion_control=drop)

        r = self.robot
        ctl, sim = self.role in ("controller", "hil"), self.role in ("sim", "hil")
        if ctl:
            self._pubs.update({"state": pub(key(r, "state")), "cables": pub(key(r, "cables")),
                               "timing": pub(key(r, "timing")), "events": pub(key(r, "events"))})
            for i in self.node_ids:
                self._pubs[f"actuators/{i}"] = pub(key(r, "actuators", i))
            self._decl.append(s.liveliness().declare_token(key(r, "alive", "controller")))
        if sim:
            self._pubs["sim/truth"] = pub(key(r, "sim", "truth"))
            self._decl.append(s.liveliness().declare_token(key(r, "alive", "sim")))
        if ctl:
            cfg_payload = encode(message(r, 0.0, config=self.config))
            self._cfg_reply = cfg_payload
            for name in ("config", "status"):
                self._queryables[name] = s.declare_queryable(key(r, name), zenoh.handlers.RingChannel(QUERY_RING))
                self._decl.append(self._queryables[name])
            self._enc = enc
        self._thread = threading.Thread(target=self._work, name=f"telemetry-{self.role}", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._queryables = {}  # a worker still running (a blocked put) answers no more
        for d in list(self._node_tokens.values()) + self._decl + list(self._pubs.values()):
            try:
                d.undeclare()
            except Exception:  # pragma: no cover - already gone with the session
                pass
        self._node_tokens.clear()
        self._decl, self._pubs = [], {}  # a second close() has nothing left to undeclare
        if self._session is not None:
            self._session.close()
            self._session = None

    def _serve_queries(self) -> None:
        """Answer the waiting queries the gates allow (worker thread)."""
        for name, qb in list(self._queryables.items()):
            gate = self._gates[name]
            while gate.take():
                try:
                    q = qb.try_recv()
                except Exception:  # undeclared by close() meanwhile
                    return
                if q is None:
                    gate.give_back()
                    break
                try:
                    q.reply(q.key_expr, self._status_payload() if name == "status" else self._cfg_reply,
                            encoding=self._enc)
                    self.queries_answered += 1
                except Exception as e:  # the querier gone: nothing to answer
                    log.debug("telemetry: %s query not answered: %s", name, e)

    def _status_payload(self) -> bytes:
        """The status answer, encoded once per change and only when asked for (worker thread, which
        also updates ``_status``)."""
        if self._status_dirty:
            st = self._status
            self._status_reply = encode(message(self.robot, st.get("t", 0.0),
                                                **{k: v for k, v in st.items() if k != "t"}))
            self._status_dirty = False
        return self._status_reply

    # ------------------------------------------------------------- loop side
    def _offer(self, kind: str, t: float, payload: Any) -> None:
        if len(self._q) == self._q.maxlen:
            self.dropped += 1
        self._q.append((kind, t, payload, time.time()))  # stamped when taken, not when encoded

    def on_cycle(self, snap: CycleSnapshot) -> None:
        """A controller cycle's snapshot (give it every :attr:`every_state` cycles): O(1)."""
        self._offer("ctrl", snap.t, snap)

    def on_timing(self, snap: CycleSnapshot) -> None:
        """A snapshot with its timing (give it every :attr:`every_timing` cycles): O(1)."""
        self._offer("timing", snap.t, snap)

    def event(self, kind: str, info: dict[str, Any], t: float = 0.0) -> None:
        self._offer("event", t, (kind, dict(info)))

    def summary(self, s: Mapping[str, Any], t: float) -> None:
        """The run's end: a ``summary`` event (:func:`run_summary`) with the nodes' final states, so a
        viewer shows how the run ended and not the last sample before it; also the ``status`` answer."""
        info = run_summary(s)
        self._offer("event", t, ("summary", info))

    def truth_tap(self, tr: Any) -> None:
        self._n_truth += 1
        if self._n_truth % self.every_state == 0:
            self._offer("truth", tr.t, tr)

    # ----------------------------------------------------------- worker side
    BUDGET = 5e-5  # s of work per turn before the GIL is handed back (the loop yields it in its waits)

    def _work(self) -> None:
        clock = time.perf_counter
        while not self._stop.is_set() or self._q:
            if self._queryables:
                self._serve_queries()
            if not self._q:
                time.sleep(0.01)  # idle: poll at 100 Hz (the dashboard stream rate)
                continue
            # A turn: samples for at most BUDGET, then give the GIL back. The loop thread hands the
            # GIL over only while it waits for its next deadline (Pacer / lockstep driver), so the
            # worker runs in the loop's idle time, in slices short enough not to make it late.
            end = clock() + self.BUDGET
            while self._q and clock() < end:
                kind, t, payload, wall = self._q.popleft()
                try:
                    self._publish(kind, t, payload, wall)
                except Exception as e:  # never let telemetry take anything else down
                    log.warning("telemetry: %s sample not published: %s", kind, e)
            time.sleep(0)

    def _put(self, name: str, msg: dict[str, Any]) -> None:
        p = self._pubs.get(name)
        if p is not None:
            p.put(encode(msg))
            self.published += 1

    def _publish(self, kind: str, t: float, payload: Any, wall: float | None = None) -> None:
        r = self.robot
        if kind == "ctrl":
            sn: CycleSnapshot = payload
            fm, lm, delta, tens, now = sn.fm, sn.lm, sn.delta, sn.tension, sn.bus_time
            mode = int(sn.mode)
            self._put("state", message(r, t, wall, tau=sn.tau, mode=mode, p_plan=sn.p_plan, p_est=sn.p_est,
                                       v_est=sn.v_est, guard_s=sn.guard_s))
            n = len(fm)
            self._put("cables", message(r, t, wall, fa=tens[:n], fb=tens[n:], margin=self.margin,
                                        min=None if tens[0] != tens[0] else float(min(tens))))
            nodes = [(v.node, int(v.state), int(v.fault), v.last_status) for v in sn.nodes]
            cycles = sn.cycle
            for k, (i, st, fault, last) in enumerate(nodes):
                self._put(f"actuators/{i}", message(r, t, wall, node=i, fm=float(fm[k]), lm=float(lm[k]),
                                                    delta=float(delta[k]), state=st, fault=fault))
                fresh = last is not None and now - last <= self.heartbeat_timeout
                if fresh and i not in self._node_tokens and self._session is not None:
                    self._node_tokens[i] = self._session.liveliness().declare_token(key(r, "nodes", i, "alive"))
                elif not fresh and i in self._node_tokens:
                    self._node_tokens.pop(i).undeclare()
            self._status.update(t=t, cycles=cycles, mode=mode, nodes={i: st for i, st, _, _ in nodes})
            self._status_dirty = True
        elif kind == "timing":
            st = payload.timing
            summ = st.summary() if st.periods else {}
            self._put("timing", message(r, t, wall, misses=st.misses, cycles=payload.cycle, window=1000, **summ,
                                        telemetry_dropped=self.dropped))
        elif kind == "event":
            k, info = payload
            self._status["last_event"] = k
            if k == "estop":
                self._status["estop"] = info
            elif k == "summary":
                self._status.update(ended=True, summary=info)
            self._status_dirty = True
            self._put("events", message(r, t, wall, kind=k, info=info))
        elif kind == "truth":
            tr = payload
            self._put("sim/truth", message(r, t, wall, p=tr.p, pdot=tr.v, lm=tr.lm, delta=tr.delta,
                                           tension_a=tr.tension_a,
                                           tension_b=tr.tension_b, min_tension=tr.min_tension,
                                           slack_events=tr.slack_events))
