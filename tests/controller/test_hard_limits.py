"""Limits nobody can override: safety settings within bounds, faults naming parts the robot
has, hard pre-flight limits under --force, bad options and files exit 2, a log replay that
cannot move a rig by accident."""

from __future__ import annotations

import json
import threading

import can
import numpy as np
import pytest

from cableloop.app.compose import build, load
from cableloop.cli import main
from cableloop.controller.preflight import preflight, require_feasible
from cableloop.controller.trajectory import Sample
from cableloop.errors import InfeasibleError
from cableloop.firmware_iface.canlog import TapBus
from cableloop.firmware_iface.frames import make_cmd, make_node_ctrl, parse
from cableloop.firmware_iface.states import Mode
from tests.conftest import CONFIGS

PLANAR = CONFIGS / "planar.toml"


def _config(tmp_path, section: str, line: str):
    text = PLANAR.read_text()
    assert f"[{section}]" in text
    p = tmp_path / "c.toml"
    p.write_text(text.replace(f"[{section}]", f"[{section}]\n{line}", 1))
    return p


@pytest.mark.parametrize("section,line,key", [
    ("can", "command_timeout = 3600.0", "can.command_timeout"),
    ("can", "heartbeat_timeout = 30.0", "can.heartbeat_timeout"),
    ("can", "heartbeat_timeout = 0.04", "can.heartbeat_timeout"),  # not longer than status_period
    ("control", "force_limit = 1000.0", "control.force_limit"),
    ("control", "stroke_limit = 0.6", "control.stroke_limit"),
    ("control", "tension_margin = 0.0", "control.tension_margin"),
])
def test_safety_settings_out_of_bounds_exit_2_naming_the_key(tmp_path, capsys, section, line, key):
    rc = main(["hil", str(_config(tmp_path, section, line)), "--periods", "1", "--json"])
    captured = capsys.readouterr()
    assert rc == 2 and key in captured.err
    assert "cycles" not in captured.out  # nothing ran


def test_the_bounds_are_where_they_are_said_to_be(tmp_path):
    load(_config(tmp_path, "can", "command_timeout = 0.2"))  # the bound itself is accepted
    load(_config(tmp_path, "control", "force_limit = 160.0"))


@pytest.mark.parametrize("fault,what", [("break:cable=a3", "cable 'a3'"), ("silent:node=3", "node 3"),
                                        ("jump:node=0,size=0.01", "node")])
def test_faults_naming_parts_the_robot_lacks_exit_2(capsys, fault, what):
    rc = main(["hil", str(PLANAR), "--fault", fault, "--periods", "1", "--json"])
    assert rc == 2 and what in capsys.readouterr().err


def test_force_does_not_override_the_workspace(capsys):
    rc = main(["hil", str(PLANAR), "--to", "0.5,0.5", "--force", "--json"])
    out = capsys.readouterr()
    assert rc == 3 and "hard limits" in out.err and ("workspace" in out.err or "hull" in out.err)


def test_force_still_overrides_the_soft_limits():
    rig = build(load(PLANAR).cfg)
    from cableloop.controller.trajectory import Sinusoid
    from cableloop.mechanism.frequency import direction_vector

    traj = Sinusoid(direction_vector(rig.mech, "centre"), 0.15, 30.0, periods=1, ramp_periods=1)
    rep = preflight(rig.mech, rig.cfg.control, traj)
    assert rep.problems and not rep.hard_problems
    with pytest.raises(InfeasibleError):
        require_feasible(rep)
    require_feasible(rep, force=True)


class _NaNPlan:
    duration, dim = 1.0, 2

    def sample(self, t):
        t = np.asarray(t, float)
        p = np.zeros(t.shape + (2,))
        p[t > 0.5] = np.nan
        return Sample(t, p, np.zeros_like(p), np.zeros_like(p))


def test_a_non_finite_plan_is_refused_even_with_force():
    rig = build(load(PLANAR).cfg)
    rep = preflight(rig.mech, rig.cfg.control, _NaNPlan())
    assert rep.hard_problems and "not finite" in rep.hard_problems[0]
    with pytest.raises(InfeasibleError, match="not finite"):
        require_feasible(rep, force=True)


@pytest.mark.parametrize("argv,option", [
    (["hil", str(PLANAR), "--duration", "inf"], "--duration"),
    (["hil", str(PLANAR), "--duration", "nan"], "--duration"),
    (["can", "busload", str(PLANAR), "--rate", "-5"], "--rate"),
    (["can", "busload", str(PLANAR), "--rate", "0"], "--rate"),
    (["can", "monitor", str(PLANAR), "--duration", "inf"], "--duration"),
    (["hil", str(PLANAR), "--to", "nan,0"], "--to"),
])
def test_absurd_options_exit_2_naming_the_option(capsys, argv, option):
    assert main(argv) == 2
    assert option in capsys.readouterr().err


@pytest.mark.parametrize("content,name", [(None, "missing.log"), ("[mechanism]\nkind = 1\n", "c.toml"),
                                          ("(1.0) can0 zzz#00\n", "bad.log"), ("\x00\xff\xfe garbage", "bin.asc")])
def test_can_decode_of_a_file_that_is_no_log_exits_2(tmp_path, capsys, content, name):
    p = tmp_path / name
    if content is not None:
        p.write_bytes(content.encode("latin-1"))
    assert main(["can", "decode", str(p)]) == 2
    assert str(p) in capsys.readouterr().err


def test_replay_onto_a_bus_that_may_reach_hardware_needs_live(tmp_path, capsys):
    log = tmp_path / "r.log"
    log.write_text("(1.000000) can0 010#0000000000000000\n")
    rc = main(["can", "replay", str(PLANAR), str(log), "-i", "udp_multicast"])
    assert rc == 2 and "--live" in capsys.readouterr().err


def test_replay_strips_enable_and_force_frames(tmp_path, capsys):
    log = tmp_path / "r.log"
    inner = can.Bus(interface="virtual", channel="replay-src")
    tap = TapBus(inner, log, clock=iter([0.0, 0.001, 0.002, 0.003]).__next__)
    tap.send(make_node_ctrl(1, 1, 0))  # enable all
    tap.send(make_cmd(1, [Mode.HOLD, Mode.HOLD, Mode.DISABLED], [0.0, 0.0, 0.0]))
    tap.send(make_cmd(2, [Mode.FORCE, Mode.FORCE, Mode.DISABLED], [50.0, -50.0, 0.0]))
    tap.send(make_node_ctrl(2, 2, 0))  # disable all
    tap.shutdown()
    inner.shutdown()
    got: list[can.Message] = []
    listener = can.Bus(interface="virtual", channel="replay-dst")

    def listen() -> None:
        while (m := listener.recv(timeout=1.0)) is not None:
            got.append(m)

    th = threading.Thread(target=listen)
    th.start()
    rc = main(["can", "replay", str(PLANAR), str(log), "-i", "virtual", "-c", "replay-dst", "--json"])
    th.join()
    listener.shutdown()
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out == {"frames": 2, "stripped": 2}
    assert [m.arbitration_id for m in got] == [0x010, 0x020]
    hold, disable = parse(got[0]), parse(got[1])  # the HOLD CMD and the disable went out
    assert Mode.FORCE not in hold.modes and disable.command == 2
