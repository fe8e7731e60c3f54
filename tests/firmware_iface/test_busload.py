"""Bus load: the worst-case stuffing bound against bit-level stuffing of real frames."""

import random

import pytest

from cableloop.firmware_iface.busload import cyclic_load, frame_bits
from cableloop.firmware_iface.frames import make_cmd, make_feedback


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
