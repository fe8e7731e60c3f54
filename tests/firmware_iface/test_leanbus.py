"""LeanVirtualBus: the same channel semantics as python-can's VirtualBus, cheaper copies."""

import can
import pytest

from cableloop.firmware_iface.leanbus import LeanVirtualBus


def _msg(data=b"\x01\x02"):
    return can.Message(arbitration_id=0x123, data=bytearray(data), is_extended_id=False)


@pytest.mark.parametrize("tx_lean,rx_lean", [(True, True), (True, False), (False, True)])
def test_interoperates_with_stock_virtual_bus(tx_lean, rx_lean):
    mk = (lambda: LeanVirtualBus(channel="lean-interop"), lambda: can.Bus(interface="virtual", channel="lean-interop"))
    with (mk[0] if tx_lean else mk[1])() as tx, (mk[0] if rx_lean else mk[1])() as rx:
        m = _msg()
        tx.send(m)
        m.data[0] = 0xFF  # the sender's buffer is not shared with the receiver
        got = rx.recv(1.0)
        assert got is not None and bytes(got.data) == b"\x01\x02" and got.arbitration_id == 0x123
        assert got.is_rx and not got.is_extended_id and got.channel == "lean-interop"
        assert tx.recv(0) is None  # no own messages by default
        assert rx.recv(0) is None


def test_receive_own_messages_and_fan_out():
    with LeanVirtualBus(channel="lean-fan", receive_own_messages=True) as a, \
            LeanVirtualBus(channel="lean-fan") as b, LeanVirtualBus(channel="lean-fan") as c:
        a.send(_msg(b"\x07"))
        own = a.recv(0)
        assert own is not None and not own.is_rx
        for bus in (b, c):
            got = bus.recv(0)
            assert got is not None and bytes(got.data) == b"\x07"


def test_shutdown_leaves_the_channel():
    from can.interfaces.virtual import channels

    a = LeanVirtualBus(channel="lean-shut")
    with LeanVirtualBus(channel="lean-shut") as b:
        a.shutdown()
        assert len(channels["lean-shut"]) == 1
        b.send(_msg())  # no receiver left: nothing raises
    assert "lean-shut" not in channels
    with pytest.raises(can.CanOperationError):
        a.send(_msg())


def test_recv_timeout_waits():
    import time

    with LeanVirtualBus(channel="lean-wait") as a:
        t0 = time.monotonic()
        assert a.recv(0.05) is None
        assert time.monotonic() - t0 >= 0.04


FIELDS = [s for s in can.Message.__slots__ if s != "__weakref__"]


def _fields(m):
    return {k: getattr(m, k) for k in FIELDS}


@pytest.mark.parametrize("kw", [dict(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False),
                                dict(arbitration_id=0x1ABCDE, data=bytearray(b"\x09" * 12), is_fd=True, dlc=12,
                                     bitrate_switch=True, error_state_indicator=True),
                                dict(arbitration_id=0x7, is_remote_frame=True, dlc=3, is_extended_id=False),
                                dict(is_error_frame=True, timestamp=5.0)])
def test_a_received_copy_is_the_constructors_message_with_its_own_payload(kw):
    from cableloop.firmware_iface.leanbus import received_copy

    m = can.Message(**kw)
    got = received_copy(m, 12.5, "ch", False)
    assert _fields(got) == _fields(can.Message(**{**kw, "timestamp": 12.5, "channel": "ch", "is_rx": False,
                                                  "dlc": m.dlc}))
    assert got.data is not m.data and type(got.data) is bytearray


def test_the_frame_builder_makes_the_constructors_message():
    from cableloop.firmware_iface import frames

    for aid, data in ((frames.CMD_ID, bytes(range(8))), (0x201, b""), (0x102, bytearray(b"\xff" * 8))):
        got = frames.message(aid, data)
        assert _fields(got) == _fields(can.Message(arbitration_id=aid, data=data, is_extended_id=False))
        assert type(got.data) is bytearray and got.data is not data
