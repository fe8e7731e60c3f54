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


def test_a_page_opened_later_gets_each_robots_last_seconds_then_the_events():
    from cableloop.telemetry import dash

    hub = Hub()
    robots = ("r1", "r2", "r3", "r4")
    kinds = ("state", "cables", "timing", "sim/truth", "actuators/1", "actuators/2")
    for r in robots:
        hub.heard(r)
        hub.configs[r] = {"config": {}}
    for k in range(2000):  # 20 s at 100 Hz of 4 robots' six streams: more than a page is ever sent
        for r in robots:
            for kind in kinds:
                hub.push({"key": f"cableloop/{r}/{kind}", "msg": {"t": k / 100}}, r)
    hub.push({"key": "cableloop/r1/events", "msg": {"t": 19.99, "kind": "summary"}}, "r1")
    q = list(hub.add_client())
    assert [x["key"] for x in q[:4]] == [f"cableloop/{r}/config" for r in robots]  # configs survive
    assert q[-1]["msg"]["kind"] == "summary"  # events after the streams
    for r in robots:
        ts = [x["msg"]["t"] for x in q if x["key"] == f"cableloop/{r}/state"]
        assert ts == sorted(ts) and ts[-1] == 19.99  # each robot's newest, in order
        assert 19.99 - ts[0] <= dash.HISTORY_S + 1e-9 and len(ts) >= 600
    assert len(q) <= dash.CLIENT_QUEUE
    # A robot that starts a new run (its clock back at 0) drops the old run's history.
    hub.push({"key": "cableloop/r1/state", "msg": {"t": 0.01}}, "r1")
    assert [x["msg"]["t"] for x in hub.recent["r1"]] == [0.01]
