import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cableloop.firmware_iface.codec import DBC_PATH, FrameError, codec
from cableloop.firmware_iface.e2e import crc8, frame_crc

db = cantools.database.load_file(str(DBC_PATH), strict=True)


def signal_values(msg):
    """Hypothesis strategy: every signal on its grid within [min, max]."""
    parts = {}
    for s in msg.signals:
        if s.name == "Crc":
            continue
        lo = round((s.minimum - s.offset) / s.scale)
        hi = round((s.maximum - s.offset) / s.scale)
        parts[s.name] = st.integers(lo, hi).map(lambda r, s=s: r * s.scale + s.offset)
    return st.fixed_dictionaries(parts)


@pytest.mark.parametrize("name", [m.name for m in db.messages])
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_fast_codec_matches_cantools_byte_for_byte(name, data):
    msg = db.get_message_by_name(name)
    vals = data.draw(signal_values(msg))
    ours = codec().encode(name, vals)
    ref = bytearray(msg.encode({**vals, "Crc": 0}, strict=True))
    ref[0] = frame_crc(msg.frame_id, ref)
    assert ours == bytes(ref)
    got_name, dec = codec().decode(msg.frame_id, ours)
    ref_dec = msg.decode(ours, decode_choices=False)
    assert got_name == name
    assert dec == pytest.approx(ref_dec, abs=0)
    # The positional packer (the per-cycle path) against cantools too.
    packed = codec().packer(name)(*(vals[k] for k in codec().signal_order(name)))
    assert packed == bytes(ref)
    # and the positional decoder (the receive path) against cantools' decode
    assert codec().unpacker(msg.frame_id)(ours) == tuple(ref_dec[s.name] for s in msg.signals)


def test_packer_checks_ranges_and_arity():
    pack = codec().packer("FB1")
    with pytest.raises(ValueError, match=r"FB1\.Position: 0.7 outside"):
        pack(1, 0.7, 0.0)
    with pytest.raises(TypeError, match="Deflection"):  # the missing signal is named
        pack(1, 0.0)


def test_crc8_check_value():
    assert crc8(b"123456789") == 0x4B  # CRC-8/SAE-J1850


def test_strict_range():
    with pytest.raises(ValueError, match=r"CMD\.Force2: 170.0 outside"):
        codec().encode("CMD", {"Counter": 0, "Mode1": 1, "Mode2": 1, "Mode3": 1, "Force1": 0, "Force2": 170.0,
                               "Force3": 0})
    with pytest.raises(ValueError, match="Mode1: missing"):
        codec().encode("CMD", {"Counter": 0})


def valid_cmd():
    return codec().encode("CMD", {"Counter": 1, "Mode1": 1, "Mode2": 1, "Mode3": 0, "Force1": 5, "Force2": -5,
                                  "Force3": 0})


@pytest.mark.parametrize("aid,data,reason", [
    (0x555, bytes(8), "unknown_id"),
    (0x010, valid_cmd()[:7], "dlc"),
    (0x010, bytes([valid_cmd()[0] ^ 1]) + valid_cmd()[1:], "crc"),
    (0x011, valid_cmd(), "unknown_id"),
])
def test_decode_rejects(aid, data, reason):
    with pytest.raises(FrameError) as e:
        codec().decode(aid, data)
    assert e.value.reason == reason


def test_out_of_range_raw_value_is_rejected():
    """Force1 raw 0x3FFF = 163.83 N is representable in 15 bits but above the DBC max 160 N."""
    word = (3 << 8) | (1 << 12) | (0x3FFF << 19)
    data = bytearray(word.to_bytes(8, "little"))
    data[0] = frame_crc(0x010, data)
    with pytest.raises(FrameError) as e:
        codec().decode(0x010, bytes(data))
    assert e.value.reason == "range"


def test_crc_covers_the_id():
    """The same payload moved to another node's id fails its CRC."""
    fb = codec().encode("FB1", {"Counter": 2, "Position": 0.1, "Deflection": 0.01})
    with pytest.raises(FrameError, match="crc"):
        codec().decode(0x102, fb)


def test_protocol_md_lists_every_estop_reason_with_its_code():
    import re

    from cableloop.firmware_iface.states import EstopReason
    from tests.conftest import ROOT

    text = (ROOT / "firmware_iface/PROTOCOL.md").read_text()
    block = text[text.index("ESTOP `Reason`"):]
    listed = {int(c): n for c, n in re.findall(r"(\d+) ([a-z0-9_]+)", block[:block.index("\n\n")])}
    assert listed == {int(r): r.name.lower() for r in EstopReason}
