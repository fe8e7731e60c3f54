"""The controller's own CMD back from the bus (``open_bus(own_echoes=True)``): reported to the
master with its time stamp (when the SYNC went out), then dropped: never applied, never
logged twice, never counted as a reject."""

from __future__ import annotations

import itertools

import can

from cableloop.firmware_iface.bus import OwnEchoFilter
from cableloop.firmware_iface.canlog import TapBus, read_log
from cableloop.firmware_iface.codec import CMD_ID, ESTOP_ID, NODE_CTRL_ID
from cableloop.firmware_iface.master import BusMaster

_channels = itertools.count()


def _pair(report: bool = True):
    """(controller's bus reporting its echoes, a node's bus): python-can's virtual bus with
    receive_own_messages=True models the loopback (time stamps: time.time())."""
    ch = f"sync-echo-{next(_channels)}"
    looped = can.Bus(interface="virtual", channel=ch, receive_own_messages=True)
    return OwnEchoFilter(looped, report_echoes=report), can.Bus(interface="virtual", channel=ch)


def test_echoes_are_reported_with_their_time_stamp_then_dropped():
    a, b = _pair()
    seen = []
    a.on_echo = seen.append
    with a, b:
        a.send(can.Message(arbitration_id=0x010, data=b"\x00\x01", is_extended_id=False))
        b.send(can.Message(arbitration_id=0x101, data=b"\x07", is_extended_id=False))
        other = a.recv(timeout=0.05)
        assert other.arbitration_id == 0x101 and a.recv(timeout=0.02) is None  # the echo never came out
        assert len(seen) == 1 and seen[0].arbitration_id == 0x010 and a.echoes == 1
        node_copy = b.recv(timeout=0.05)
        assert abs(node_copy.timestamp - seen[0].timestamp) < 0.01  # the same send, the same instant


def test_master_takes_the_echo_of_this_cycles_sync_only(tmp_path):
    a, b = _pair()
    log = tmp_path / "run.log"
    tap = TapBus(a, log)
    with b:
        m = BusMaster(tap, [1, 2], echoes=a)
        assert a.on_echo == m._own_echo  # subscribed through the seam, under the tap
        m.send_command([1, 1], [0.5, -0.5])
        m.drain()
        assert m.sync_echo is not None and m.sync_echo[0] == m.cycle == 1
        t1 = m.sync_echo[1]
        # the second SYNC's echo, read only after a third SYNC went out (the counter moved on):
        # it is not this cycle's, so it does not time it
        m.send_command([1, 1], [0.5, -0.5])
        m.send_ctrl(1)
        m._cmd_counter = (m._cmd_counter + 1) & 0xF
        m.cycle += 1
        m.drain()
        assert m.sync_echo == (1, t1)
        assert sum(m.rejects.values()) == 0 and m.own_echoes == 3
        assert all(v.feedback is None for v in m.nodes.values())
        tap.shutdown()
        a.shutdown()
    frames = read_log(log)
    assert len([f for f in frames if f.arbitration_id == CMD_ID]) == 2  # each sent frame logged once
    assert not any(f.is_rx for f in frames) and tap.frames == 3


def test_a_bus_opened_without_echo_reports_gives_the_master_none():
    a, b = _pair(report=False)
    with a, b:
        m = BusMaster(a, [1, 2])  # no echo source given
        assert a.on_echo is None
        m.send_command([1, 1], [0.0, 0.0])
        m.drain()
        assert m.sync_echo is None and a.echoes == 1  # dropped all the same


def test_a_foreign_frame_on_our_ids_is_not_taken_for_an_echo():
    a, b = _pair()
    with a, b:
        m = BusMaster(a, [1, 2], echoes=a)
        m.send_command([1, 1], [0.0, 0.0])
        m.drain()
        first = m.sync_echo
        # another sender's CMD with the next counter: not one of ours in flight
        data = bytearray(8)
        data[1] = (m._cmd_counter + 1) & 0xF
        b.send(can.Message(arbitration_id=CMD_ID, data=bytes(data), is_extended_id=False))
        m.drain()
        assert m.sync_echo == first and m.own_echoes == 1 and sum(m.rejects.values()) == 0


class FilterBus(can.BusABC):  # records the filters that reach it
    def __init__(self):
        self.installed = None
        self.channel_info = "fake-socketcan"
        super().__init__(channel="vcan0")

    def set_filters(self, filters=None):
        self.installed = filters

    def send(self, msg, timeout=None):
        pass

    def _recv_internal(self, timeout):
        return None, False


def test_kernel_filters_reach_the_bus_under_the_wrappers():
    """The run's master talks to TapBus(OwnEchoFilter(SocketCAN)): the kernel filters (FB,
    STATUS, and our own ids for their echoes) must reach the bus beneath."""
    for wrap in (lambda b: TapBus(b, None), lambda b: TapBus(OwnEchoFilter(b, report_echoes=True), None)):
        inner = FilterBus()
        BusMaster(wrap(inner), [1, 2])
        assert inner.installed is None  # a bus without kernel filters gets none (software ones drop error frames)
        BusMaster(wrap(inner), [1, 2], kernel_filters=True)
        ids = sorted(f["can_id"] for f in inner.installed)
        assert ids == sorted([CMD_ID, NODE_CTRL_ID, ESTOP_ID, 0x101, 0x102, 0x701, 0x702])
        assert all(f["can_mask"] == 0x7FF and not f["extended"] for f in inner.installed)
