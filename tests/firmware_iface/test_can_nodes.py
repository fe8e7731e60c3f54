"""`cableloop can nodes`: the operator's way back from FAULT (states shown; with --clear the
documented NODE_CTRL clear_fault, to READY, never further), and a foreign clear_fault after
an e-stop that must not let motion resume."""

from __future__ import annotations

import json
import threading

import pytest

from cableloop.app import compose
from cableloop.app.hil import run_hil
from cableloop.cli import main
from cableloop.config import load_config
from cableloop.firmware_iface.codec import CMD_ID, NODE_CTRL_ID
from cableloop.firmware_iface.frames import CTRL_ENABLE, parse
from cableloop.firmware_iface.master import BusMaster
from cableloop.firmware_iface.states import Fault, Mode, State
from tests.conftest import CONFIGS
from tests.controller.test_supervision import _paper_sinusoid


class _Nodes:
    """The config's virtual nodes served in a thread on ``channel`` (wall clock)."""

    def __init__(self, config: str, channel: str, faults: tuple[str, ...] = ()) -> None:
        import can

        self.rig = compose.load(CONFIGS / config)
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.sim = compose.simulator(self.rig, self.bus, mode="realtime", extra_faults=faults)
        self._stop = threading.Event()
        self._t = threading.Thread(target=self.sim.run, kwargs={"stop": self._stop.is_set}, daemon=True)

    def __enter__(self) -> _Nodes:
        self._t.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._t.join(5)
        self.bus.shutdown()


def _nodes(capsys, channel, *extra):
    rc = main(["can", "nodes", str(CONFIGS / "planar.toml"), "-i", "virtual", "-c", channel, "--json", *extra])
    return rc, json.loads(capsys.readouterr().out)


def test_nodes_shows_states_and_clear_brings_fault_back_to_ready_only(capsys):
    with _Nodes("planar.toml", "nodes-a") as n:
        for node in n.sim.nodes:
            node.raise_fault(Fault.ESTOP)
        rc, out = _nodes(capsys, "nodes-a")
        assert rc == 0 and {v["state"] for v in out["nodes"].values()} == {"FAULT"}
        assert {v["fault"] for v in out["nodes"].values()} == {"ESTOP"}
        assert all(node.state is State.FAULT for node in n.sim.nodes)  # showing changes nothing
        rc, out = _nodes(capsys, "nodes-a", "--clear")
        assert rc == 0 and out["cleared"] == ["1", "2"]
        assert {v["state"] for v in out["nodes"].values()} == {"READY"}
        assert all(node.state is State.READY and not node.applies_force for node in n.sim.nodes)


def test_clear_gets_through_to_nodes_that_heard_another_controller(capsys):
    """The nodes saw NODE_CTRL counters of an earlier controller: the first frames of a new
    sender are out of order for them; the command retries until they take a new sequence."""
    with _Nodes("planar.toml", "nodes-b") as n:
        for node in n.sim.nodes:
            node._ctrl_counter.check(2)  # the last controller's NODE_CTRL counter was 2
            node.raise_fault(Fault.COMMAND_TIMEOUT)
        rc, out = _nodes(capsys, "nodes-b", "--clear")
        assert rc == 0 and {v["state"] for v in out["nodes"].values()} == {"READY"}


def test_a_silent_node_is_exit_4(capsys):
    with _Nodes("planar.toml", "nodes-c", faults=("silent:node=2",)):
        rc, out = _nodes(capsys, "nodes-c", "--wait", "0.3")
    assert rc == 4 and out["silent"] == ["2"] and out["nodes"]["1"]["state"] == "READY"


def test_bad_wait_is_exit_2(capsys):
    rc = main(["can", "nodes", str(CONFIGS / "planar.toml"), "--wait", "nan"])
    assert rc == 2 and "--wait" in capsys.readouterr().err


def test_a_foreign_clear_after_an_estop_does_not_resume_motion(tmp_path):
    """Someone else's clear_fault while the controller is still on the bus after its e-stop:
    the nodes go to READY, but no enable and no FORCE command follows: motion needs a new run."""
    cfg = load_config(CONFIGS / "planar.toml")
    log = tmp_path / "run.log"
    box: dict = {}

    def on_event(kind, info):
        if kind == "estop":
            box["estop"] = True

    def on_cycle(ctrl, tr):
        box.setdefault("ctrl", ctrl)

    # The foreign sender: a second master on the controller's own bus, sending clear_fault
    # right after the e-stop (from the controller's event hook, i.e. while it still runs).
    import cableloop.controller.loop as loop

    real = loop.Controller.do_estop

    def estop_then_foreign_clear(self, stop):
        real(self, stop)
        foreign = BusMaster(self.master.bus, [1, 2])
        for _ in range(4):  # past the counter check, as a determined sender would
            foreign.clear_fault(0)

    mp = pytest.MonkeyPatch()
    mp.setattr(loop.Controller, "do_estop", estop_then_foreign_clear)
    try:
        res = run_hil(cfg, _paper_sinusoid(cfg, periods=4), faults=("freeze:node=1,at=1.5",), can_log=log,
                      on_event=on_event, on_cycle=on_cycle)
    finally:
        mp.undo()
    s = res.summary
    assert s["estop"] is not None and box.get("estop")
    # the nodes took the foreign clear (READY) while the controller waited on the bus, and stayed
    assert all(n.state is State.READY and not n.applies_force for n in res.simulator.nodes)
    # nothing of the controller's after its e-stop asks for motion
    from cableloop.firmware_iface.canlog import read_log

    frames = read_log(log)
    first_estop = next(k for k, f in enumerate(frames) if f.arbitration_id == 0)
    after = frames[first_estop:]
    for f in after:
        if f.arbitration_id == NODE_CTRL_ID:
            assert parse(f).command != CTRL_ENABLE
        if f.arbitration_id == CMD_ID:
            assert Mode.FORCE not in parse(f).modes
