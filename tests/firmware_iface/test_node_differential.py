"""The Python node logic (node.py) and the firmware's C logic (c/cl_node.c) are one specification:
fed the same random frame and time sequences (valid, corrupted, stale, reordered, e-stops, clears,
timeouts, local faults, foreign and malformed frames), they must agree on every state, fault,
setpoint, reject count and byte they send, after every step."""

from __future__ import annotations

import math

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cableloop.firmware_iface import cnode
from cableloop.firmware_iface.codec import REJECT_REASONS, load_database
from cableloop.firmware_iface.e2e import frame_crc
from cableloop.firmware_iface.node import NodeLogic
from cableloop.firmware_iface.states import Fault

DB = load_database()
IDS = [0x000, 0x010, 0x020, 0x101, 0x102, 0x103, 0x701, 0x702, 0x703]


def raw_frame(name: str, raw: dict[str, int], crc_ok: bool = True) -> can.Message:
    """A frame with raw (unscaled) signal values, in range or not, sealed with the E2E CRC."""
    m = DB.get_message_by_name(name)
    values = {s.name: raw.get(s.name, 0) for s in m.signals}
    data = bytearray(m.encode(values, scaling=False, strict=False))
    data[0] = frame_crc(m.frame_id, data) ^ (0 if crc_ok else 0x5A)
    return can.Message(arbitration_id=m.frame_id, data=data, is_extended_id=False)


# Counters are drawn as steps from the last one sent (mostly +1: the sequences reach ENABLED and
# force mode; 0 repeats, 8..15 go back); the frame is built when the step runs.
steps = st.sampled_from([1] * 8 + [0, 2, 7, 8, 9, 15])
ok_crc = st.sampled_from([True] * 7 + [False])
cmd = st.tuples(st.just("CMD"), steps, st.fixed_dictionaries({
    "Mode1": st.sampled_from([1, 1, 1, 0, 2, 3]), "Mode2": st.sampled_from([1, 1, 1, 0, 2, 3]),
    "Mode3": st.sampled_from([1, 1, 1, 0, 2, 3]),
    "Force1": st.integers(-16000, 16000) | st.integers(-16384, 16383),
    "Force2": st.integers(-16000, 16000) | st.integers(-16384, 16383),
    "Force3": st.integers(-16000, 16000) | st.integers(-16384, 16383)}), ok_crc)
ctrl = st.tuples(st.just("NODE_CTRL"), steps, st.fixed_dictionaries({
    "Command": st.sampled_from([1, 1, 2, 3, 3, 0, 4, 15]), "Node": st.sampled_from([0, 0, 1, 2, 3, 4, 255])}), ok_crc)
enable = st.tuples(st.just("NODE_CTRL"), st.just(1), st.just({"Command": 1, "Node": 0}), st.just(True))
clear = st.tuples(st.just("NODE_CTRL"), st.just(1), st.just({"Command": 3, "Node": 0}), st.just(True))
estop = st.tuples(st.just("ESTOP"), steps, st.fixed_dictionaries({"Reason": st.integers(0, 15)}), st.booleans())
foreign = st.builds(lambda name, c, a, b, ok: ("frame", raw_frame(name, {"Counter": c, "Position": a, "Deflection": b,
                                                                          "State": a % 8, "Fault": b % 256,
                                                                          "Force": a % 40000 - 20000,
                                                                          "Velocity": b % 40000 - 20000}, ok)),
                    st.sampled_from(["FB1", "FB2", "FB3", "STATUS1", "STATUS2", "STATUS3"]), st.integers(0, 15),
                    st.integers(-524288, 524287), st.integers(-32768, 32767), st.booleans())
garbage = st.builds(lambda i, d, ext, rem, err, fd: ("frame", can.Message(
    arbitration_id=i, data=bytearray(d), is_extended_id=ext, is_remote_frame=rem, is_error_frame=err, is_fd=fd,
    check=False)), st.one_of(st.sampled_from(IDS), st.integers(0, 0x7FF)), st.binary(max_size=12),
    st.booleans(), st.booleans(), st.booleans(), st.booleans())
mutation = st.tuples(st.just("mutate"), st.one_of(cmd, ctrl, estop),
                     st.sampled_from(["flip", "cut", "grow", "extended", "remote", "error"]), st.integers(0, 63))


def mutate(msg: can.Message, how: str, k: int) -> can.Message:
    """A well-formed frame with a flipped bit, a changed length or a flag set."""
    data = bytearray(msg.data)
    if how == "flip":
        data[(k % (8 * len(data))) // 8] ^= 1 << (k % 8)
    elif how == "cut":
        data = data[:k % len(data)]
    elif how == "grow":
        data += bytes(1 + k % 3)
    return can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=how == "extended",
                       is_remote_frame=how == "remote", is_error_frame=how == "error", check=False)


def ties(scale: float, lo: int, hi: int) -> st.SearchStrategy[float]:
    """Readings exactly half-way between two raw values (where rounding rules differ)."""
    return st.integers(lo, hi).map(lambda k: (k + 0.5) * scale).filter(lambda v: (v / scale) % 1 == 0.5)


readings = st.floats(-0.6, 0.6) | ties(1e-6, -1000, 1000) | ties(4e-6, -1000, 1000) | st.sampled_from(
    [math.nan, 0.5, -0.5, 0.5000005, 0.1300021, -0.1])
ops = st.one_of(
    cmd, cmd, cmd, cmd, enable, clear, ctrl, estop, foreign, garbage, mutation,
    st.tuples(st.just("time"), st.one_of(st.integers(0, 2000), st.integers(0, 200_000))),
    st.tuples(st.just("to_deadline"), st.integers(-1, 1)),  # to the watchdog's or the STATUS period's edge
    st.tuples(st.just("to_deadline"), st.integers(-1, 1)),
    st.tuples(st.just("to_status"), st.integers(-1, 1)),
    st.tuples(st.just("fault"), st.sampled_from(list(Fault)[1:])),
    st.tuples(st.just("feedback"), readings, readings),
    st.tuples(st.just("status"), st.floats(-330, 330) | ties(0.01, -1000, 1000) | st.just(math.nan),
              st.floats(-3.3, 3.3) | ties(1e-4, -1000, 1000)),
)


def snapshot(n) -> dict:
    return {"state": n.state, "fault": n.fault, "mode": n.mode, "force": n.force_setpoint,
            "rejects": n.rejects.as_dict(), "e2e": n.e2e_rejects, "applies": n.applies_force,
            "safe": n.in_safe_state, "last_cmd_us": None if n.last_valid_cmd is None else round(n.last_valid_cmd * 1e6)}


def outcome(fn):
    try:
        r = fn()
    except ValueError:
        return "ValueError"
    return bytes(r.data) + r.arbitration_id.to_bytes(2, "little") if isinstance(r, can.Message) else r


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(node=st.integers(1, 3), timeout_us=st.sampled_from([50_000, 20_000, 1_000]),
       seq=st.lists(ops, min_size=1, max_size=60))
def test_python_and_c_node_logic_agree_step_by_step(node, timeout_us, seq):
    params = {"command_timeout": timeout_us * 1e-6, "status_period": 0.05, "safe_decel": 12.0, "safe_ramp": 0.05}
    py, c = NodeLogic(node, **params), cnode.CNodeLogic(node, **params)
    py.boot()
    c.boot()
    t_us, last_status_us = 0, None
    sent = {"CMD": 0, "NODE_CTRL": 0, "ESTOP": 0}  # the last counter sent per kind
    for k, op in enumerate(seq):
        if op[0] in sent or op[0] == "mutate":
            name, step, raw, ok = op if op[0] in sent else op[1]
            sent[name] = (sent[name] + step) & 0xF
            msg = raw_frame(name, {"Counter": sent[name], **raw}, ok)
            op = ("frame", msg if op[0] in sent else mutate(msg, op[2], op[3]))
        if op[0] in ("time", "to_deadline", "to_status"):
            if op[0] == "time":
                t_us += op[1]
            else:
                ref = py.last_valid_cmd if op[0] == "to_deadline" else last_status_us
                span = timeout_us if op[0] == "to_deadline" else 50_000
                if ref is not None:
                    t_us = max(t_us, round(ref * 1e6) + span + op[1])
        now = t_us * 1e-6
        if op[0] == "frame":
            got = (py.on_frame(op[1], now), c.on_frame(op[1], now))
        elif op[0] in ("time", "to_deadline", "to_status"):
            py.tick(now)
            c.tick(now)
            got = (py.status_due(now), c.status_due(now))
        elif op[0] == "fault":
            py.raise_fault(op[1])
            c.raise_fault(op[1])
            got = (None, None)
        elif op[0] == "feedback":
            got = (outcome(lambda: py.feedback(op[1], op[2])), outcome(lambda: c.feedback(op[1], op[2])))
        else:
            got = (outcome(lambda: py.status(now, op[1], op[2])), outcome(lambda: c.status(now, op[1], op[2])))
            if got[0] != "ValueError":
                last_status_us = now
        assert got[0] == got[1], f"step {k} {op}: returned {got}"
        assert snapshot(py) == snapshot(c), f"step {k} {op}"


# Independent of both implementations: each reject reason from PROTOCOL.md, one frame each.
def _cases() -> list[tuple[str, can.Message]]:
    good = raw_frame("CMD", {"Counter": 1, "Mode1": 1, "Force1": 100})
    return [
        ("unknown_id", can.Message(arbitration_id=0x555, data=bytearray(8), is_extended_id=False)),
        ("unknown_id", can.Message(arbitration_id=0x10, data=good.data, is_extended_id=True)),
        ("dlc", can.Message(arbitration_id=0x10, data=good.data[:7], is_extended_id=False)),
        ("crc", raw_frame("CMD", {"Counter": 1, "Mode1": 1}, crc_ok=False)),
        ("range", raw_frame("CMD", {"Counter": 1, "Mode1": 3})),
        ("range", raw_frame("CMD", {"Counter": 1, "Force2": 16001})),
        ("range", raw_frame("NODE_CTRL", {"Counter": 1, "Command": 0})),
        ("remote", can.Message(arbitration_id=0x10, is_remote_frame=True, dlc=8, is_extended_id=False)),
        ("error_frame", can.Message(arbitration_id=0x10, is_error_frame=True, data=good.data)),
    ]


@pytest.mark.parametrize("impl", ["python", "c"])
@pytest.mark.parametrize("reason, msg", _cases(), ids=lambda v: v if isinstance(v, str) else "")
def test_each_reject_reason_is_counted_and_nothing_applied(impl, reason, msg):
    n = (NodeLogic if impl == "python" else cnode.CNodeLogic)(1)
    n.boot()
    assert n.on_frame(msg, 0.001) is False
    assert n.rejects.as_dict() == {r: int(r == reason) for r in REJECT_REASONS}
    assert n.e2e_rejects == int(reason in ("dlc", "crc", "range") and not msg.is_extended_id)
    assert n.last_valid_cmd is None and n.force_setpoint == 0.0


@pytest.mark.parametrize("impl", ["python", "c"])
def test_stale_and_repeated_counters_are_refused(impl):
    n = (NodeLogic if impl == "python" else cnode.CNodeLogic)(1)
    n.boot()
    sent = [(c, raw_frame("CMD", {"Counter": c})) for c in (3, 3, 2, 11, 4, 10)]
    got = [n.on_frame(m, 0.001 * k) for k, (_, m) in enumerate(sent)]
    # 3 fresh; 3 repeated; 2 and 11 out of order (gap 15, 8); 4 fresh (gap 1); 10 fresh (gap 6)
    assert got == [True, False, False, False, True, True]
    assert n.rejects["repeated"] == 1 and n.rejects["out_of_order"] == 2
