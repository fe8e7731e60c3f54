"""Telemetry over zenoh: key space, schema, queryables, liveliness, and that
publishing can never hold up the control loop."""

from __future__ import annotations

import dataclasses
import json
import threading
import time

import numpy as np
import pytest

zenoh = pytest.importorskip("zenoh")

from cableloop.app.hil import run_hil  # noqa: E402
from cableloop.config import load_config  # noqa: E402
from cableloop.controller.trajectory import Sinusoid  # noqa: E402
from cableloop.mechanism.frequency import direction_vector  # noqa: E402
from cableloop.mechanism.geometry import Mechanism  # noqa: E402
from cableloop.telemetry.publisher import Telemetry  # noqa: E402
from cableloop.telemetry.schema import SCHEMA_VERSION, decode, encode, key, message  # noqa: E402
from cableloop.telemetry.session import open_session  # noqa: E402
from tests.conftest import CONFIGS, ROOT  # noqa: E402
from tests.telemetry.helpers import connector, free_port, listener, wait_for  # noqa: E402


def _traj(cfg, periods=2):
    mech = Mechanism.from_sections(cfg.mechanism, cfg.spring)
    return Sinusoid(direction_vector(mech, "centre"), 0.1, 10.0, periods=periods, ramp_periods=1)


def test_schema_roundtrip_and_rejects():
    m = message("r1", 1.5, p=np.array([1.0, float("nan")]), x=float("inf"))
    back = decode(encode(m))
    assert back["v"] == SCHEMA_VERSION and back["robot"] == "r1" and back["p"] == [1.0, None] and back["x"] is None
    with pytest.raises(ValueError, match="not a cableloop"):
        decode(json.dumps({"v": 99}).encode())
    with pytest.raises(ValueError, match="not JSON"):
        decode(b"\xff")
    assert key("r1", "actuators", 2) == "cableloop/r1/actuators/2"
    with pytest.raises(ValueError, match="collide with the message header"):
        message("r1", 0.0, v=[1.0, 2.0])  # a velocity may not shadow the schema version


def test_hil_publishes_every_key_with_config_status_and_liveliness():
    cfg = load_config(CONFIGS / "spatial.toml")
    port = free_port()
    got: dict[str, list] = {}
    alive: set[str] = set()
    seen_during: dict[str, object] = {}
    with open_session(listener(port)) as s:
        sub = s.declare_subscriber("cableloop/**", lambda x: got.setdefault(str(x.key_expr), []).append(
            decode(x.payload.to_bytes())))
        live = s.liveliness().declare_subscriber("cableloop/**", lambda x: alive.add(str(x.key_expr)))

        def probe(ctrl, truth):
            if ctrl.cycles == 1500 and "config" not in seen_during:
                seen_during["config"] = [decode(r.ok.payload.to_bytes()) for r in
                                         s.get("cableloop/labX/config", timeout=3.0) if r.ok is not None]
                seen_during["status"] = [decode(r.ok.payload.to_bytes()) for r in
                                         s.get("cableloop/labX/status", timeout=3.0) if r.ok is not None]

        sec = dataclasses.replace(connector(port), robot="labX")
        res = run_hil(cfg, _traj(cfg), telemetry=sec, on_cycle=probe)
        assert wait_for(lambda: "cableloop/labX/events" in got and len(got["cableloop/labX/events"]) >= 3)
        sub.undeclare()
        live.undeclare()
    s_ = res.summary
    want = {"state", "cables", "timing", "events", "sim/truth", "actuators/1", "actuators/2", "actuators/3"}
    assert {k.split("/", 2)[2] for k in got} >= want
    for k, msgs in got.items():
        assert all(m["v"] == SCHEMA_VERSION and m["robot"] == "labX" for m in msgs), k
    # decimation: ~state_rate over the run, not the 1 kHz loop rate
    sim_s = s_["simulated_s"]
    assert 0.5 * 100 * sim_s < len(got["cableloop/labX/state"]) <= 1.1 * 100 * sim_s
    # time stamps increase
    ts = [m["t"] for m in got["cableloop/labX/state"]]
    assert all(b >= a for a, b in zip(ts, ts[1:]))
    kinds = [m["kind"] for m in got["cableloop/labX/events"]]
    assert kinds[:2] == ["enable", "force"] and kinds[-2:] == ["disable", "summary"]
    # the run's end as the nodes (the simulator's own state machines) ended it, and its figures
    end = got["cableloop/labX/events"][-1]
    assert end["info"]["node_states"] == {str(k): v for k, v in s_["sim"]["node_states"].items()}
    assert end["info"]["completed"] is True and end["info"]["cycles"] == s_["cycles"]
    assert end["t"] >= got["cableloop/labX/events"][-2]["t"]
    cfg_msg = seen_during["config"][0]
    assert cfg_msg["config"]["mechanism"]["kind"] == "spatial"
    assert 100 < seen_during["status"][0]["cycles"] <= 1500  # the latest the worker published
    assert {"cableloop/labX/alive/controller", "cableloop/labX/alive/sim"} <= alive
    assert {f"cableloop/labX/nodes/{i}/alive" for i in (1, 2, 3)} <= alive
    # truth vs estimate as published agree with the run's own figure
    est = np.array([m["p_est"] for m in got["cableloop/labX/state"] if m["mode"] == 1])
    assert est.shape[0] > 100 and s_["estimator_rms"] < 1e-4


def test_a_publisher_that_blocks_forever_costs_the_loop_nothing(monkeypatch):
    """The worker's put hangs (a stalled link): the loop runs exactly as without telemetry,
    samples are dropped and counted."""
    cfg = load_config(CONFIGS / "planar.toml")
    base = run_hil(cfg, _traj(cfg)).summary
    hang = threading.Event()
    monkeypatch.setattr(Telemetry, "_put", lambda self, name, msg: hang.wait())
    port = free_port()
    try:
        s = run_hil(cfg, _traj(cfg), telemetry=dataclasses.replace(listener(port), queue=64)).summary
    finally:
        hang.set()
    assert s["completed"] and s["cycles"] == base["cycles"] and s["deadline_misses"] == base["deadline_misses"] == 0
    assert s["tracking_rms"]["truth"] == pytest.approx(base["tracking_rms"]["truth"], rel=1e-9)
    assert s["telemetry"]["dropped"] > 100


def test_stalled_subscriber_does_not_stall_the_run():
    cfg = load_config(CONFIGS / "planar.toml")
    port = free_port()
    calls = []
    with open_session(listener(port)) as s:
        sub = s.declare_subscriber("cableloop/**", lambda x: (calls.append(1), time.sleep(0.5)))
        t0 = time.monotonic()
        res = run_hil(cfg, _traj(cfg), telemetry=connector(port))
        wall = time.monotonic() - t0
        sub.undeclare()
    assert res.summary["completed"] and res.summary["deadline_misses"] == 0
    assert calls  # it did receive (slowly)
    assert wall < 0.5 * len(calls) + 30  # not paced by the subscriber's 0.5 s per sample


def test_bad_endpoint_is_a_config_error_before_anything_moves(capsys):
    from cableloop.cli import main

    assert main(["hil", str(CONFIGS / "planar.toml"), "--zenoh-connect", "127.0.0.1:7447"]) == 2
    assert "--zenoh-connect: expected zenoh endpoints like tcp/" in capsys.readouterr().err


def test_reply_gate_allows_its_rate_and_burst_and_counts_the_rest():
    from cableloop.telemetry.publisher import ReplyGate

    now = [0.0]
    g = ReplyGate(rate=100.0, burst=20.0, clock=lambda: now[0])
    assert sum(g.take() for _ in range(50)) == 20  # the burst, then nothing
    got = 0
    for _ in range(3000):  # 1 s of 3000 queries/s
        now[0] += 1 / 3000
        got += g.take()
    assert 99 <= got <= 101
    g.give_back()
    assert g.take() and not g.take()




def test_a_query_flood_gets_the_rate_and_the_run_does_not_notice():
    """3,000 status queries/s from another process during a HIL run: answered at QUERY_RATE (the
    rest end unanswered in zenoh's ring), each answer the latest status the worker encoded; the
    run is the one without the flood."""
    import subprocess
    import sys

    from cableloop.telemetry.publisher import QUERY_RATE

    cfg = load_config(CONFIGS / "planar.toml")
    port = free_port()
    with open_session(listener(port), mode="router"):  # the router both connect to
        sec = dataclasses.replace(connector(port), robot="labF", mode="client")
        quiet = run_hil(cfg, _traj(cfg, periods=6), telemetry=sec)
        flood = subprocess.Popen([sys.executable, str(ROOT / "scripts/query_flooder.py"), str(port), "12", "3000",
                                  "cableloop/labF/status"], stdout=subprocess.PIPE, text=True)
        time.sleep(1.0)
        res = run_hil(cfg, _traj(cfg, periods=6), telemetry=sec)
        out = json.loads(flood.communicate(timeout=60)[0])
    s_ = res.summary
    assert s_["completed"] and s_["estop"] is None
    # a flood: at least 3× the answer rate got out over its 12 s (3,000/s asked; a busy host
    # slows the flooder itself down)
    assert out["asked"] > 3 * QUERY_RATE * 12
    answers = out["cycles"]
    assert 50 < len(answers) <= QUERY_RATE * s_["wall_s"] * 1.2 + 40, (len(answers), s_["wall_s"])
    assert s_["telemetry"]["queries_answered"] >= len(answers)
    assert len(set(answers)) > 10 and max(answers) > 100  # the worker's latest status, as it advanced
    assert s_["tracking_rms"] == quiet.summary["tracking_rms"]  # lockstep: the same run
    # what the flood costs a real-time loop (misses, compute p99): scripts/bench_query_flood.py


def test_messages_carry_the_wall_time_the_sample_was_taken_not_when_it_was_encoded(monkeypatch):
    tel = Telemetry(listener(free_port()), role="controller", rate=1000.0, node_ids=(1,), tension_margin=1.0,
                    heartbeat_timeout=0.25)
    sent: list[dict] = []
    monkeypatch.setattr(tel, "_put", lambda name, msg: sent.append(msg))
    before = time.time()
    tel.event("guard", {"s": 0.5}, t=1.25)
    after = time.time()
    time.sleep(0.3)  # the worker gets to it later
    tel._publish(*tel._q.popleft())
    assert sent[0]["t"] == 1.25 and before <= sent[0]["wall"] <= after < time.time() - 0.25
