"""Foxglove and MCAP: a live robot through ``cableloop foxglove`` read by a WebSocket client
speaking the Foxglove protocol, the same run recorded as MCAP and read back with the ``mcap``
reader, replayed from MCAP, and the full-rate trace as MCAP. Everything on 127.0.0.1."""

from __future__ import annotations

import json
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("zenoh")
pytest.importorskip("foxglove")
pytest.importorskip("mcap")
websocket = pytest.importorskip("websocket")

from mcap.reader import make_reader  # noqa: E402

from cableloop.mechanism.geometry import Mechanism  # noqa: E402
from cableloop.telemetry.foxglove_bridge import pulleys_of  # noqa: E402
from tests.conftest import CONFIGS  # noqa: E402
from tests.telemetry.helpers import endpoint, free_port, wait_for  # noqa: E402

BIN = str(Path(sys.executable).with_name("cableloop"))


def _popen(*args: str) -> subprocess.Popen:
    return subprocess.Popen([BIN, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _accepts(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _end(p: subprocess.Popen, timeout: float = 30) -> tuple[str, str]:
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
    return p.communicate(timeout=timeout)


def _messages(path: Path):
    """(topic, schema name, schema encoding, log_time, publish_time, payload) in file order."""
    with open(path, "rb") as fh:
        for schema, ch, msg in make_reader(fh).iter_messages(log_time_order=False):
            yield ch.topic, schema.name, schema.encoding, msg.log_time, msg.publish_time, json.loads(msg.data)


def _subscribe(ws, sid: int, channel_id: int) -> None:
    ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": sid, "channelId": channel_id}]}))


def _distinct_ports(n: int) -> list[int]:
    ports: list[int] = []
    while len(ports) < n:
        p = free_port()
        if p not in ports:
            ports.append(p)
    return ports


def test_live_robot_over_foxglove_websocket_and_recorded_as_mcap(tmp_path):
    zfox, zrec, wport = _distinct_ports(3)
    fox = _popen("foxglove", "--port", str(wport), "--zenoh-listen", endpoint(zfox), "--duration", "600", "--json")
    rec_file = tmp_path / "run.mcap"
    rec = _popen("record", str(rec_file), "--zenoh-listen", endpoint(zrec), "--duration", "600", "--json")
    hil = None
    he = ""
    try:
        assert wait_for(lambda: _accepts(wport) and _accepts(zfox) and _accepts(zrec), 60), \
            "foxglove/record never listened"
        ws = websocket.create_connection(f"ws://127.0.0.1:{wport}", subprotocols=["foxglove.sdk.v1"], timeout=2)
        info = json.loads(ws.recv())
        assert info["op"] == "serverInfo"
        hil = _popen("hil", str(CONFIGS / "planar.toml"), "--periods", "25", "--robot", "foxA",
                     "--zenoh-connect", endpoint(zfox), "--zenoh-connect", endpoint(zrec), "--json")
        channels: dict[str, dict] = {}
        wanted = {"/foxA/state", "/foxA/scene", "/foxA/nodes", "/foxA/cables"}
        subs: dict[int, str] = {}
        sub_of: dict[int, int] = {}  # channel id -> subscription id
        retries = 0
        got: dict[str, list] = {t: [] for t in wanted}
        end = time.monotonic() + 400  # room for a kernel compile on a loaded machine
        hil_end: float | None = None
        while time.monotonic() < end and not all(len(v) >= 20 for v in got.values()):
            if hil_end is None and hil.poll() is not None:
                hil_end = time.monotonic()
            if hil_end is not None and time.monotonic() > hil_end + 10:
                break  # the run is over and nothing more is coming
            try:
                m = ws.recv()
            except websocket.WebSocketTimeoutException:
                continue
            if isinstance(m, str):
                op = json.loads(m)
                if op["op"] == "advertise":
                    for c in op["channels"]:
                        channels[c["topic"]] = c
                        if c["topic"] in wanted:
                            sid = len(subs) + 1
                            subs[sid] = c["topic"]
                            sub_of[c["id"]] = sid
                            _subscribe(ws, sid, c["id"])
                elif op["op"] == "status" and op.get("message", "").startswith("Unknown channel ID: "):
                    # foxglove-sdk sends an advertisement before it registers the channel for
                    # subscriptions: a subscribe that arrives in between is refused; a client retries.
                    cid = int(op["message"].rsplit(" ", 1)[1])
                    if cid in sub_of and retries < 50:
                        retries += 1
                        time.sleep(0.01)
                        _subscribe(ws, sub_of[cid], cid)
                continue
            assert m[0] == 0x01  # MessageData: opcode, u32 subscription id, u64 log time (ns), payload
            sid, ns = struct.unpack_from("<IQ", m, 1)
            got[subs[sid]].append((ns, m[13:]))
        ws.close()
        counts = {k: len(v) for k, v in got.items()}
        if not all(n >= 20 for n in counts.values()):
            if hil.poll() is None:
                hil.kill()
            _, he = hil.communicate(timeout=60)
            fox.send_signal(signal.SIGTERM)
            _, fe = fox.communicate(timeout=30)
            pytest.fail(f"too few Foxglove messages {counts}, channels {sorted(channels)}; "
                        f"hil rc {hil.returncode}: {he[-3000:]}\nfoxglove: {fe[-3000:]}")
        ho, he = hil.communicate(timeout=300)
        assert hil.returncode == 0, he
        summary = json.loads(ho)
    finally:
        if hil is not None and hil.poll() is None:
            hil.kill()
        fo, fe = _end(fox)
        ro, re_ = _end(rec)
    assert fox.returncode == 0 and rec.returncode == 0, fe + re_

    # Channels carry the kinds' JSON Schemas.
    st = channels["/foxA/state"]
    assert st["encoding"] == "json" and st["schemaEncoding"] == "jsonschema"
    assert {"p_est", "p_plan", "t", "wall"} <= set(json.loads(st["schema"])["properties"])
    assert channels["/foxA/scene"]["schemaName"] == "foxglove.SceneUpdate"
    # State messages: the sample's own wall stamp is the log time; time runs forward.
    states = [(ns, json.loads(p)) for ns, p in got["/foxA/state"]]
    assert all(abs(ns - round(m["wall"] * 1e9)) < 1000 for ns, m in states)
    assert all(b[1]["t"] > a[1]["t"] for a, b in zip(states, states[1:]))
    nodes = json.loads(got["/foxA/nodes"][-1][1])["nodes"]
    assert set(nodes) == {"1", "2"} and {n["state_name"] for n in nodes.values()} <= {"READY", "ENABLED", "FAULT"}
    # The scene is protobuf (foxglove.SceneUpdate): its sphere positions include the pulleys of planar.toml
    # (Fig. 3 square of half side 0.30 m), as little-endian doubles.
    mech = Mechanism.planar(0.30, 0.25, 0.5, 5.0)
    blob = got["/foxA/scene"][-1][1]
    for p in np.vstack([mech.a, mech.b]):
        assert struct.pack("<d", float(p[0])) in blob and struct.pack("<d", float(p[1])) in blob

    # The MCAP recording: a channel per key, a schema per kind, every sample, monotonic stamps.
    rec_sum = json.loads(ro)
    rows = list(_messages(rec_file))
    assert rec_sum["recorded"] == len(rows) and rec_sum["format"] == "mcap"
    assert len(rows) >= 0.98 * summary["telemetry"]["published"]
    topics = {r[0] for r in rows}
    assert {"cableloop/foxA/state", "cableloop/foxA/cables", "cableloop/foxA/actuators/1",
            "cableloop/foxA/sim/truth", "cableloop/foxA/timing", "cableloop/foxA/events"} <= topics
    by_topic: dict[str, list] = {}
    for topic, sname, senc, log_t, pub_t, msg in rows:
        assert senc == "jsonschema" and sname.startswith("cableloop.")
        assert pub_t == int(msg["wall"] * 1e9)  # publish time: when the sample was taken
        assert pub_t <= log_t + 50_000_000  # received after it was taken (50 ms of clock slack)
        by_topic.setdefault(topic, []).append((log_t, pub_t, msg["t"]))
    for topic, seq in by_topic.items():
        for col in range(3):
            vals = [s[col] for s in seq]
            assert vals == sorted(vals), (topic, col)
    n_state = len(by_topic["cableloop/foxA/state"])
    assert n_state == pytest.approx(summary["cycles"] / 10, rel=0.05)  # state_rate 100 Hz of a 1 kHz loop

    # Replayed from MCAP into a fresh viewer.
    p2 = free_port()
    echo = _popen("echo", "cableloop/**", "--zenoh-listen", endpoint(p2), "--json", "--duration", "40",
                  "--count", "150")
    assert wait_for(lambda: _accepts(p2), 20)
    short = tmp_path / "short.mcap"
    _copy_first(rec_file, short, 150)
    rep = subprocess.run([BIN, "replay", str(short), "--speed", "50", "--zenoh-connect", endpoint(p2), "--json"],
                         capture_output=True, text=True, timeout=60)
    assert rep.returncode == 0, rep.stderr
    assert json.loads(rep.stdout)["replayed"] == 150
    eo, _ = echo.communicate(timeout=60)
    assert len([x for x in eo.splitlines() if x.strip()]) == 150


def _copy_first(src: Path, dst: Path, n: int) -> None:
    from cableloop.telemetry.recording import McapWriter

    w = McapWriter(dst)
    for k, (topic, _, _, log_t, _, msg) in enumerate(_messages(src)):
        if k >= n:
            break
        ch = w.channel(topic, topic.split("/")[2])
        w.add(ch, log_t, json.dumps(msg).encode(), int(msg["wall"] * 1e9))
    w.close()


def test_trace_as_mcap_has_every_cycle_and_reproduces_the_summarys_tracking(tmp_path):
    out = tmp_path / "trace.mcap"
    r = subprocess.run([BIN, "hil", str(CONFIGS / "spatial.toml"), "--periods", "2", "--ramp-periods", "1",
                        "--robot", "tr1", "--trace", str(out), "--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    rows = list(_messages(out))
    assert len(rows) == s["cycles"] == s["trace"]["rows"]
    assert {x[0] for x in rows} == {"/tr1/trace"} and rows[0][1] == "cableloop.trace"
    assert [x[5]["cycle"] for x in rows] == list(range(1, len(rows) + 1))
    assert all(x[3] == round(x[5]["t"] * 1e9) for x in rows)  # log time: the controller clock
    force = np.array([x[5]["force_mode"] for x in rows])
    true = np.array([x[5]["p_true"] for x in rows])[force]
    plan = np.array([x[5]["p_plan"] for x in rows])[force]
    est = np.array([x[5]["p_est"] for x in rows])[force]
    assert np.sqrt(np.mean(np.sum((true - plan) ** 2, 1))) == pytest.approx(s["tracking_rms"]["truth"], rel=1e-9)
    assert np.sqrt(np.mean(np.sum((est - true) ** 2, 1))) == pytest.approx(s["estimator_rms"], rel=1e-9)


def test_pulleys_of_a_config_payload_are_the_mechanisms():
    """The bridge's pulleys from the ``config`` queryable against the model's own geometry."""
    from cableloop.app.compose import config_dict, load
    from cableloop.telemetry.schema import decode, encode, message

    for name in ("planar.toml", "spatial.toml"):
        rig = load(CONFIGS / name)
        pa, pb = pulleys_of(decode(encode(message("r", 0.0, config=config_dict(rig.cfg)))))
        d = rig.mech.a.shape[1]
        assert np.allclose(np.array(pa)[:, :d], rig.mech.a) and np.allclose(np.array(pb)[:, :d], rig.mech.b)
    assert pulleys_of({"config": {"mechanism": {"kind": "planar", "size": "<script>"}}}) is None
    assert pulleys_of({"config": {"mechanism": {"pulleys_a": [[1, "x"]], "pulleys_b": [[0, 0]]}}}) is None


def test_record_mcap_without_a_writable_directory_is_exit_2(tmp_path):
    r = subprocess.run([BIN, "record", str(tmp_path / "no" / "r.mcap"), "--duration", "1", "--json"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "r.mcap" in json.loads(r.stdout)["error"]


def test_replay_of_a_truncated_mcap_is_exit_2(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\x01" * 40)
    r = subprocess.run([BIN, "replay", str(bad), "--json"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "bad.mcap" in json.loads(r.stdout)["error"]


def test_foxglove_with_a_bad_port_is_exit_2_naming_it():
    r = subprocess.run([BIN, "foxglove", "--port", "70000", "--duration", "1", "--json"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "--port" in json.loads(r.stdout)["error"] and "Traceback" not in r.stderr
