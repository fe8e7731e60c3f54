"""Bus load: the worst-case stuffing bound against bit-level stuffing of real frames."""

import random

import pytest

from cableloop.firmware_iface.bus import has_wire
from cableloop.firmware_iface.busload import cycle_window, cyclic_load, frame_bits
from cableloop.firmware_iface.frames import make_cmd, make_feedback, make_status
from cableloop.firmware_iface.states import Fault, State


def crc15(bits):
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return [(crc >> (14 - i)) & 1 for i in range(15)]


def stuffed_length(aid, data):
    """Bits on the wire of a classic standard frame, with its actual stuff bits."""
    bits = [0] + [(aid >> (10 - i)) & 1 for i in range(11)] + [0, 0, 0]
    bits += [(len(data) >> (3 - i)) & 1 for i in range(4)]
    for byte in data:
        bits += [(byte >> (7 - i)) & 1 for i in range(8)]
    bits += crc15(bits)
    stuff, run, last = 0, 0, None
    for b in bits:
        run = run + 1 if b == last else 1
        last = b
        if run == 5:
            stuff += 1
            last, run = 1 - b, 1  # the stuff bit starts a new run
    return len(bits) + stuff + 1 + 2 + 7 + 3


def test_bound_holds_for_real_frames():
    rng = random.Random(3)
    for n in range(0, 9):
        worst = max(stuffed_length(rng.randrange(0x800), bytes(rng.choice([0, 255, rng.randrange(256)])
                                                                 for _ in range(n))) for _ in range(3000))
        assert worst <= frame_bits(n)
        assert 47 + 8 * n <= worst


def test_our_frames_within_bound():
    for m in (make_cmd(5, [1, 1, 1], [0.0, -0.01, 0.0]), make_feedback(3, 15, -0.5, 0.0)):
        assert stuffed_length(m.arbitration_id, m.data) <= frame_bits(len(m.data))


def test_spatial_1khz_under_half_the_bus():
    bl = cyclic_load(3, 1000.0, 1_000_000, 0.05)
    assert bl.load <= 0.50
    assert bl.load == pytest.approx((frame_bits(8) * 1000 + 3 * frame_bits(6) * 1000 + 3 * frame_bits(8) * 20) / 1e6)


def test_fd_is_lighter():
    assert cyclic_load(3, 1000.0, fd=True, data_bitrate=5_000_000).load < cyclic_load(3, 1000.0).load


@pytest.mark.parametrize("n", [2, 3])
def test_a_cycles_frames_on_the_wire_lie_inside_the_window(n):
    """Bit-level lengths of real CMD/FB frames (random contents) against the window's bounds:
    never shorter than the unstuffed sum, never longer than the worst case less its STATUS."""
    rng = random.Random(n)
    w = cycle_window(n, 1_000_000)
    status = stuffed_length(*(lambda m: (m.arbitration_id, m.data))(
        make_status(1, 3, State.ENABLED, Fault.NONE, 12.5, -0.25, 0)))
    assert status <= frame_bits(8)
    assert w.least * 1e6 == pytest.approx((47 + 64) + n * (47 + 48))  # 8-byte CMD, 6-byte FB, no stuff bits
    assert w.most * 1e6 == pytest.approx(2 * frame_bits(8) + n * frame_bits(6))
    for _ in range(300):
        cmd = make_cmd(rng.randrange(16), [rng.choice([0, 1, 2]) for _ in range(n)],
                       [rng.uniform(-50, 50) for _ in range(n)])
        bits = stuffed_length(cmd.arbitration_id, cmd.data)
        for i in range(1, n + 1):
            fb = make_feedback(i, rng.randrange(16), rng.uniform(-0.2, 0.2), rng.uniform(-0.01, 0.01))
            bits += stuffed_length(fb.arbitration_id, fb.data)
        assert w.least * 1e6 <= bits <= w.most * 1e6 - frame_bits(8)


def test_the_window_scales_with_the_bit_rate_and_fd_shortens_it():
    a, b = cycle_window(3, 1_000_000), cycle_window(3, 500_000)
    assert b.least == pytest.approx(2 * a.least) and b.most == pytest.approx(2 * a.most)
    fd = cycle_window(3, 1_000_000, fd=True, data_bitrate=5_000_000)
    assert fd.least < fd.most < a.least


def test_which_buses_have_a_wire(tmp_path):
    virtual = tmp_path / "devices" / "virtual" / "net" / "vcan0"
    real = tmp_path / "devices" / "pci0000:00" / "usb1" / "net" / "can0"
    for d in (virtual, real):
        d.mkdir(parents=True)
    net = tmp_path / "class" / "net"
    net.mkdir(parents=True)
    (net / "vcan0").symlink_to(virtual)
    (net / "can0").symlink_to(real)
    assert not has_wire("socketcan", "vcan0", net)
    assert has_wire("socketcan", "can0", net)
    assert has_wire("socketcan", "can7", net)  # not listed: checked as a wire (opening it fails anyway)
    assert not has_wire("virtual", "cableloop", net) and not has_wire("udp_multicast", "239.0.0.1", net)
    assert has_wire("pcan", "PCAN_USBBUS1", net) and has_wire("kvaser", "0", net)
