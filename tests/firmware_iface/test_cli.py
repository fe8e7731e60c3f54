import json

import pytest

from cableloop.cli import main
from cableloop.config import parse_config
from cableloop.firmware_iface.bus import BusOpenError, open_bus
from tests.conftest import CONFIGS, SOCKETCAN


def test_busload_json(capsys):
    assert main(["can", "busload", str(CONFIGS / "spatial.toml"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["nodes"] == 3 and out["rate_hz"] == 1000 and out["bus_load"] <= 0.5
    # CMD 111 + 3 FB 95 bits unstuffed; worst case 135 (STATUS) + 135 + 3·115 bits, at 1 µs a bit
    assert (out["cycle_least_us"], out["cycle_most_us"], out["feedback_wait_us"]) == pytest.approx((396, 615, 600))


@pytest.mark.skipif(SOCKETCAN is not None, reason="vcan exists here")
def test_missing_socketcan_says_how_to_create_it():
    cfg = parse_config({"mechanism": {"kind": "planar", "size": 0.3, "end_effector_mass": 0.2,
                                      "actuator_mass": 0.5}, "spring": {"preload": 20.0},
                        "can": {"interface": "socketcan", "channel": "vcan9"}})
    with pytest.raises(BusOpenError, match="ip link add dev vcan9 type vcan"):
        open_bus(cfg.can)
