"""The controller's own CMD back from the bus (``open_bus(own_echoes=True)``): marked as an
echo, never applied, never logged twice, and its time stamp taken as when the SYNC went out."""

from __future__ import annotations

import itertools

import can

from firmware_iface.bus import OwnEchoFilter
from firmware_iface.canlog import TapBus, read_log
from firmware_iface.codec import CMD_ID
from firmware_iface.master import BusMaster

_channels = itertools.count()


def _pair():
    """(controller's bus with echoes kept, a node's bus): python-can's virtual bus with
    receive_own_messages=True models udp_multicast's loopback (time stamps: time.time())."""
    ch = f"sync-echo-{next(_channels)}"
    looped = can.Bus(interface="virtual", channel=ch, receive_own_messages=True)
    return OwnEchoFilter(looped, keep=True), can.Bus(interface="virtual", channel=ch)


def test_kept_echoes_are_marked_and_keep_their_time_stamp():
    a, b = _pair()
    with a, b:
        msg = can.Message(arbitration_id=0x010, data=b"\x00\x01", is_extended_id=False)
        a.send(msg)
        b.send(can.Message(arbitration_id=0x101, data=b"\x07", is_extended_id=False))
        echo, other = a.recv(timeout=0.05), a.recv(timeout=0.05)
        assert not echo.is_rx and echo.arbitration_id == 0x010 and echo.timestamp > 0 and a.echoes == 1
        assert other.is_rx and other.arbitration_id == 0x101
        node_copy = b.recv(timeout=0.05)
        assert node_copy.is_rx and abs(node_copy.timestamp - echo.timestamp) < 0.01  # the same send


def test_master_takes_the_echo_of_this_cycles_sync_only(tmp_path):
    a, b = _pair()
    log = tmp_path / "run.log"
    tap = TapBus(a, log)
    with b:
        m = BusMaster(tap, [1, 2])
        m.send_command([1, 1], [0.5, -0.5])
        m.drain()
        assert m.sync_echo is not None and m.sync_echo[0] == m.cycle == 1
        t1 = m.sync_echo[1]
        # the second SYNC's echo, read only after a third SYNC went out (the counter moved on):
        # it is not this cycle's, so it does not time it
        m.send_command([1, 1], [0.5, -0.5])
        m._send(can.Message(arbitration_id=0x020, data=b"\x00\x01\x10\x00", is_extended_id=False))  # NODE_CTRL
        m._cmd_counter = (m._cmd_counter + 1) & 0xF  # as if the third CMD had been sent ...
        m.cycle += 1
        m.drain()  # ... before the second's echo was read
        assert m.sync_echo == (1, t1)
        assert sum(m.rejects.values()) == 0 and m.own_echoes == 3  # echoes are neither rejects nor frames
        assert all(v.feedback is None for v in m.nodes.values())
        tap.shutdown()
    frames = read_log(log)
    cmds = [f for f in frames if f.arbitration_id == CMD_ID]
    assert len(cmds) == 2 and not any(f.is_rx for f in frames)  # each sent frame logged once, as sent
    assert tap.frames == 3


def test_a_foreign_frame_on_our_ids_is_not_taken_for_an_echo():
    a, b = _pair()
    with a, b:
        m = BusMaster(a, [1, 2])
        m.send_command([1, 1], [0.0, 0.0])
        m.drain()
        first = m.sync_echo
        # another sender's CMD with our counter: is_rx, so neither an echo nor applied
        data = bytearray(can.Message(arbitration_id=CMD_ID, data=b"\x00" * 8).data)
        data[1] = m._cmd_counter
        b.send(can.Message(arbitration_id=CMD_ID, data=bytes(data), is_extended_id=False))
        m.drain()
        assert m.sync_echo == first and m.own_echoes == 1


def test_kernel_filters_reach_a_socketcan_bus_under_the_tap(tmp_path):
    """The run's master talks to TapBus(SocketCAN): the kernel filters (FB, STATUS and our own
    CMD echo) must still be installed on the SocketCAN bus beneath (they were not: the check
    looked only at the outermost bus)."""

    class SocketcanBus(can.BusABC):  # stands in for python-can's, by the name the master checks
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

    inner = SocketcanBus()
    tap = TapBus(inner, None)
    BusMaster(tap, [1, 2])
    ids = sorted(f["can_id"] for f in inner.installed)
    assert ids == [CMD_ID, 0x101, 0x102, 0x701, 0x702]
    assert all(f["can_mask"] == 0x7FF and not f["extended"] for f in inner.installed)
