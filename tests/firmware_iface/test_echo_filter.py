"""OwnEchoFilter: a bus that hands the sender its own frames back (udp_multicast's loopback),
modelled by python-can's virtual bus with receive_own_messages=True, behaves like a CAN bus."""

import itertools

import can

from cableloop.firmware_iface.bus import OwnEchoFilter

_channels = itertools.count()


def _pair():
    ch = f"echo-{next(_channels)}"
    looped = can.Bus(interface="virtual", channel=ch, receive_own_messages=True)
    return OwnEchoFilter(looped), can.Bus(interface="virtual", channel=ch)


def _msg(i, data=b"\x01\x02"):
    return can.Message(arbitration_id=i, data=data, is_extended_id=False)


def test_own_frames_never_come_back_others_do():
    a, b = _pair()
    with a, b:
        for i in range(3):
            a.send(_msg(0x010, bytes([i])))
        b.send(_msg(0x101))
        got = []
        while (m := a.recv(timeout=0.05)) is not None:
            got.append((m.arbitration_id, bytes(m.data)))
        assert got == [(0x101, b"\x01\x02")] and a.echoes == 3
        assert [bytes(b.recv(timeout=0.05).data) for _ in range(3)] == [b"\x00", b"\x01", b"\x02"]


def test_an_echo_alone_is_no_frame_and_a_repeat_of_ours_from_another_sender_is():
    a, b = _pair()
    with a, b:
        a.send(_msg(0x010))
        assert a.recv(timeout=0.02) is None  # only our echo was there: nothing received
        b.send(_msg(0x010))  # the same bytes, but ours came back already: another sender's
        m = a.recv(timeout=0.05)
        assert m is not None and m.arbitration_id == 0x010 and a.echoes == 1


def test_filters_still_apply():
    a, b = _pair()
    with a, b:
        a.set_filters([{"can_id": 0x101, "can_mask": 0x7FF}])
        b.send(_msg(0x102))
        b.send(_msg(0x101))
        a.send(_msg(0x101, b"\x09"))
        m = a.recv(timeout=0.05)
        assert m is not None and m.arbitration_id == 0x101 and bytes(m.data) == b"\x01\x02"
        assert a.recv(timeout=0.02) is None and a.echoes == 1
