"""The dashboard's bounds on untrusted input: names, payloads, Host/Origin, clients, robots."""

from __future__ import annotations

import json

import pytest

from cableloop.telemetry.dash import Hub
from cableloop.telemetry.guard import MAX_DEPTH, MAX_PAYLOAD, MAX_STRING, HostCheck, clean, decode_untrusted, robot_name


@pytest.mark.parametrize(("key", "name"), [
    ("cableloop/lab-1.a_b/state", "lab-1.a_b"), ("cableloop/<img>/state", None), ("cableloop/a b/state", None),
    ("cableloop/" + "x" * 65 + "/state", None), ("cableloop/robot", None), ("cableloop/javascript:x/events", None),
])
def test_robot_names_are_the_config_alphabet(key, name):
    assert robot_name(key) == name


def test_payloads_come_out_as_json_a_browser_parses():
    out = decode_untrusted(b'{"v":1,"t":NaN,"p":[Infinity,-Infinity,1.5],"s":"' + b"x" * 5000 + b'"}')
    assert out["t"] is None and out["p"] == [None, None, 1.5]
    assert len(out["s"]) == MAX_STRING + 1 and out["s"].endswith("…")
    json.dumps(out, allow_nan=False)
    nested: object = 1
    for _ in range(3 * MAX_DEPTH):
        nested = [nested]
    assert json.dumps(clean({"a": nested})).count("[") == MAX_DEPTH - 1
    for bad in (b"\xff\xfe{}", b'{"v":2,"t":0}', b"[" * 100_000 + b"]" * 100_000, b"x" * (MAX_PAYLOAD + 1)):
        with pytest.raises(ValueError):
            decode_untrusted(bad)


def test_host_and_origin():
    h = HostCheck("127.0.0.1", 8050, ["viewer.lab"])
    assert h.allows("127.0.0.1:8050", None) and h.allows("localhost:8050", "http://localhost:8050")
    assert h.allows("[::1]:8050", None) and h.allows("viewer.lab:8050", None)
    assert not h.allows(None, None) and not h.allows("evil.example:8050", None)
    assert not h.allows("127.0.0.1:8051", None) and not h.allows("10.0.0.5:8050", None)
    assert not h.allows("127.0.0.1:8050", "http://evil.example") and not h.allows("127.0.0.1:8050", "null")
    anyip = HostCheck("0.0.0.0", 8050)
    assert anyip.allows("10.0.0.5:8050", "http://10.0.0.5:8050") and not anyip.allows("rebind.example:8050", None)


def test_clients_and_robots_are_bounded_oldest_first():
    hub = Hub(max_clients=2, max_robots=2)
    a, b = hub.add_client(), hub.add_client()
    hub.add_client()
    assert a[-1] is None and b[-1] is not None and hub.counts["evicted_clients"] == 1
    assert hub.heard("r1") and hub.heard("r2") and not hub.heard("r1")
    hub.configs["r2"] = {"x": 1}
    assert hub.heard("r3")  # r2 was the least recently heard of
    assert list(hub.robots) == ["r1", "r3"] and "r2" not in hub.configs and hub.counts["evicted_robots"] == 1
