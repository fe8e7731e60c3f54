"""Which SYNC an FB answers: the 4-bit echo must not alias after a backlog of >= 16 frames.

A scripted node on a python-can virtual bus answers each CMD with an FB whose Position
encodes the index of the SYNC it answers (independent of the master's bookkeeping), and
can hold its answers back (a stalled node or adapter that then delivers a burst) or lose
them. Whenever the master calls an FB this cycle's, it must be this cycle's SYNC's."""

import itertools

import can
from hypothesis import given, settings
from hypothesis import strategies as st

from cableloop.firmware_iface.frames import Command, make_feedback, parse
from cableloop.firmware_iface.master import BusMaster

SCALE = 1e-3  # m of Position per SYNC index (the DBC's resolution is 1e-6 m)
_channels = itertools.count()


class ScriptedNode:
    """Node 1: per SYNC, ``answer`` (send everything held, in order), ``hold`` (keep it
    back), ``trickle`` (hold it, send the 3 oldest held: a backlog delivered over several
    cycles; ``trickleN``: N oldest) or ``lose`` (never answer it)."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus, self.held, self.k = bus, [], 0

    def on_sync(self, action: str) -> None:
        msg = self.bus.recv(timeout=1.0)
        cmd = parse(msg)
        assert isinstance(cmd, Command)
        self.k += 1
        if action != "lose":
            self.held.append(make_feedback(1, cmd.counter, (self.k % 400) * SCALE, 0.0))
        n = len(self.held) if action == "answer" else int(action[7:] or 3) if action.startswith("trickle") else 0
        for fb in self.held[:n]:
            self.bus.send(fb)
        del self.held[:n]


def _run(actions: list[str]) -> list[tuple[int, int | None]]:
    """Per cycle: (SYNC index, index the master's current FB encodes, or None if none)."""
    ch = f"fbidx-{next(_channels)}"
    with can.Bus(interface="virtual", channel=ch) as mb, can.Bus(interface="virtual", channel=ch) as nb:
        m, node = BusMaster(mb, [1]), ScriptedNode(nb)
        out = []
        for action in actions:
            m.send_command([0, 0, 0], [0.0, 0.0, 0.0])
            node.on_sync(action)
            m.collect(m.clock() + (0.05 if action == "answer" else 0.001))
            v = m.nodes[1]
            cur = round(v.feedback.position / SCALE) if v.feedback_cycle == m.cycle and v.feedback else None
            out.append((m.cycle % 400, cur))
        return out


def test_a_burst_after_a_long_hold_is_not_fused_sixteen_cycles_late():
    """20 SYNCs held back, then answered in one burst: the FB 16 behind has this cycle's
    counter. Before the fix the master took it as current and stayed 16 cycles behind for
    the rest of the run."""
    acts = ["answer"] * 10 + ["hold"] * 20 + ["answer"] * 30
    res = _run(acts)
    for k, cur in res:
        assert cur is None or cur == k, f"cycle {k}: fused the FB of SYNC {cur}"
    # a backlog makes the node suspect: nothing of it is current in the burst's cycle and
    # the next (one prompt answer after a cycle of many); from then on every FB is current
    assert all(cur == k for k, cur in res[32:]), "prompt answers after the burst must be current"
    assert all(cur == k for k, cur in res[:10])


def test_losses_beyond_the_counter_window_then_a_burst():
    """10 answers lost (past the counter's 7-frame window: a resync), then 20 held and burst."""
    acts = ["answer"] * 5 + ["lose"] * 10 + ["answer"] * 2 + ["hold"] * 20 + ["answer"] * 30
    res = _run(acts)
    for k, cur in res:
        assert cur is None or cur == k, f"cycle {k}: fused the FB of SYNC {cur}"
    assert all(cur == k for k, cur in res[-20:])


_runs = st.lists(st.tuples(st.sampled_from(["answer", "hold", "trickle", "lose"]), st.integers(1, 25)),
                min_size=1, max_size=6)


def test_a_held_answer_then_losses_is_not_taken_for_the_new_one():
    """One answer held for 16 cycles while the next 15 are lost (a stalled node with a
    one-deep receive mailbox): then its FB and the new one carry the same counter."""
    res = _run(["answer"] * 3 + ["hold"] + ["lose"] * 15 + ["answer"] * 10)
    for k, cur in res:
        assert cur is None or cur == k, f"cycle {k}: fused the FB of SYNC {cur}"
    assert all(cur == k for k, cur in res[-9:])


def test_one_answer_of_a_backlog_then_the_rest_in_one_burst():
    """Seen in a two-process run after the simulator process was stopped for 28 ms: the
    first answer of the backlog arrives alone in one cycle (anchored 16 too late), the rest
    in the next, where the answer 16 SYNCs old carries the current counter. Being read after
    a cycle with one FB made it look prompt: fused as current (the estimate jumped 20 mm,
    the cables went slack), and the master stayed 16 behind while the burst was read one
    cycle at a time. A prompt answer is the only FB of its cycle."""
    for hold in (17, 20, 28):
        res = _run(["answer"] * 5 + ["hold"] * hold + ["trickle1"] + ["answer"] * 20)
        assert all(cur is None or cur == k for k, cur in res), hold
        assert all(cur == k for k, cur in res[-5:]), hold


def test_a_backlog_delivered_over_several_cycles():
    """40 held (more than two counter wraps), then sent three per cycle: read to its end
    each cycle, the stale head never passes for current."""
    res = _run(["answer"] * 3 + ["hold"] * 40 + ["trickle"] * 25 + ["answer"] * 10)
    for k, cur in res:
        assert cur is None or cur == k, f"cycle {k}: fused the FB of SYNC {cur}"
    assert all(cur == k for k, cur in res[-9:])


@settings(max_examples=60, deadline=None)
@given(_runs)
def test_never_a_stale_fb_as_current(runs):
    """Any mix of runs of prompt answers, held answers (bursts), backlogs sent three
    per cycle, and losses."""
    actions = [a for a, n in runs for _ in range(n)]
    res = _run(actions + ["answer"] * 25)
    for k, cur in res:
        assert cur is None or cur == k, f"cycle {k}: fused the FB of SYNC {cur} ({actions})"
    assert all(cur == k for k, cur in res[-5:]), "prompt answers must be current again"


def test_an_answer_queued_before_a_late_collect_is_fused():
    """The controller process was not running at its feedback deadline (descheduled): the FB
    that came in time waits in the socket, and a collect past the deadline still reads it as
    this cycle's instead of calling the cycle's feedback missing."""
    ch = f"fbidx-{next(_channels)}"
    with can.Bus(interface="virtual", channel=ch) as mb, can.Bus(interface="virtual", channel=ch) as nb:
        m, node = BusMaster(mb, [1]), ScriptedNode(nb)
        m.send_command([0, 0, 0], [0.0, 0.0, 0.0])
        node.on_sync("answer")
        assert m.collect(m.clock() - 1.0)  # the deadline went by before the process got to it
        v = m.nodes[1]
        assert v.feedback_cycle == m.cycle and v.feedback is not None
        assert round(v.feedback.position / SCALE) == 1


def test_command_gap_is_timed_from_the_enable_and_between_commands():
    """What the nodes' watchdog measures, on the master's clock: enable → first CMD, CMD → CMD,
    the last CMD → an ESTOP; a NODE_CTRL in between is no command, a gap before the enable does
    not count."""
    t = [0.0]
    ch = f"fbidx-{next(_channels)}"
    with can.Bus(interface="virtual", channel=ch) as mb, can.Bus(interface="virtual", channel=ch):
        m = BusMaster(mb, [1], clock=lambda: t[0])
        for at, act in ((1.0, "cmd"), (5.0, "enable"), (5.12, "cmd"), (5.15, "cmd"), (5.2, "ctrl"), (5.4, "cmd")):
            t[0] = at
            if act == "cmd":
                m.send_command([0, 0, 0], [0.0, 0.0, 0.0])
            elif act == "enable":
                m.enable()
            else:
                m.disable(1)
        assert abs(m.command_gap_max - 0.25) < 1e-9
        t[0] = 5.7
        m.estop()
        assert abs(m.command_gap_max - 0.3) < 1e-9
        m.disable()
        t[0] = 9.0
        m.estop()  # after a disable (nodes READY) no watchdog runs: nothing to time
        assert abs(m.command_gap_max - 0.3) < 1e-9
