"""Opening a bus the python-can way: command line over ``[can]`` over python-can's own
configuration (environment, ``~/.canrc``), adapter options, CAN FD, and the CAN log
(written off the cycle, rotated by size, FD flags and simulated time stamps kept, a failing
disk stops the log and not the run)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import can
import pytest

from cableloop.app.bus_args import add_bus_args, bus_choice
from cableloop.cli import main
from cableloop.config import CanSection
from cableloop.errors import ConfigError
from cableloop.firmware_iface.bus import BusChoice, bus_kwargs, open_link
from cableloop.firmware_iface.canlog import TapBus, read_log
from cableloop.firmware_iface.master import BusMaster
from tests.conftest import CONFIGS, ROOT


@pytest.fixture
def no_canrc(monkeypatch, tmp_path):
    """python-can's configuration from this test's environment only."""
    monkeypatch.setenv("HOME", str(tmp_path))
    for k in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(k, raising=False)
    return monkeypatch


def test_python_can_environment_is_honoured_where_nothing_names_the_bus(no_canrc):
    no_canrc.setenv("CAN_INTERFACE", "virtual")
    no_canrc.setenv("CAN_CHANNEL", "from-env")
    assert bus_kwargs(CanSection())["channel"] == "from-env"
    # the config names it: the config wins; the command line wins over both
    assert bus_kwargs(CanSection(interface="virtual", channel="from-config"))["channel"] == "from-config"
    assert bus_kwargs(CanSection(channel="from-config"), choice=BusChoice(channel="cli"))["channel"] == "cli"
    # the HIL never takes a bus from python-can's configuration
    assert bus_kwargs(CanSection(), use_python_can_config=False)["channel"] == "cableloop"


def test_canrc_is_honoured(no_canrc, tmp_path):
    (tmp_path / ".canrc").write_text("[default]\ninterface = virtual\nchannel = from-canrc\nbitrate = 250000\n")
    kw = bus_kwargs(CanSection())
    assert (kw["interface"], kw["channel"]) == ("virtual", "from-canrc")


def test_nothing_configured_is_the_in_process_virtual_bus(no_canrc):
    kw = bus_kwargs(CanSection())
    assert (kw["interface"], kw["channel"]) == ("virtual", "cableloop")


def test_sim_command_uses_the_environment_bus(no_canrc):
    env = {**os.environ, "CAN_INTERFACE": "virtual", "CAN_CHANNEL": "x"}
    r = subprocess.run([sys.executable, "-m", "cableloop", "sim", str(CONFIGS / "planar.toml"), "--duration", "0.2",
                        "--json"], capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    bus = json.loads(r.stdout)["bus"]
    assert (bus["interface"], bus["channel"]) == ("virtual", "x")


def _args(*argv: str):
    import argparse

    p = argparse.ArgumentParser()
    add_bus_args(p, can_option=True)
    return p.parse_args(list(argv))


def test_bus_kwargs_are_passed_through_typed():
    c = bus_choice(_args("-i", "pcan", "-c", "PCAN_USBBUS1", "-b", "500000", "--bus-kwargs", "device_id=1",
                         "auto_reset=True", "name=lab"))
    assert (c.interface, c.channel, c.bitrate) == ("pcan", "PCAN_USBBUS1", 500000)
    assert c.options == {"device_id": 1, "auto_reset": True, "name": "lab"}
    kw = bus_kwargs(CanSection(), choice=c)
    assert kw["device_id"] == 1 and kw["bitrate"] == 500000 and kw["interface"] == "pcan"


@pytest.mark.parametrize("argv,option", [
    (("--bus-kwargs", "device_id"), "--bus-kwargs"),
    (("--bus-kwargs", "bitrate=5"), "--bus-kwargs"),
    (("-i", "nonesuch"), "--interface"),
    (("-b", "-5"), "--bitrate"),
    (("--can", "virtual:a", "-c", "b"), "--can"),
])
def test_bad_bus_options_name_the_option(argv, option):
    with pytest.raises(ConfigError, match=option):
        bus_choice(_args(*argv))


def test_bad_bus_option_on_the_command_line_is_exit_2(capsys):
    rc = main(["hil", str(CONFIGS / "planar.toml"), "--bus-kwargs", "oops", "--json"])
    assert rc == 2 and "--bus-kwargs" in capsys.readouterr().err


def test_fd_frames_go_out_as_fd():
    link = open_link(CanSection(interface="virtual", channel="fd-test", fd=False), choice=BusChoice(fd=True))
    node = can.Bus(interface="virtual", channel="fd-test")
    with link.bus, node:
        assert link.fd
        m = BusMaster(link.bus, [1, 2], fd=link.fd)
        m.send_command([1, 1], [1.0, -1.0])
        m.estop(1, repeats=1)
        got = [node.recv(timeout=0.5), node.recv(timeout=0.5)]
        assert all(g is not None and g.is_fd and g.bitrate_switch for g in got)
        classic = BusMaster(link.bus, [1, 2])
        classic.send_command([1, 1], [0.0, 0.0])
        assert not node.recv(timeout=0.5).is_fd


def test_the_log_keeps_fd_flags_rotates_and_is_written_off_the_cycle(tmp_path):
    inner = can.Bus(interface="virtual", channel="log-test")
    t = [100.0]
    tap = TapBus(inner, tmp_path / "run.log", clock=lambda: t[0], max_bytes=2000)
    for k in range(200):
        t[0] = 100.0 + 1e-3 * k
        tap.send(can.Message(arbitration_id=0x10, data=bytes(8), is_extended_id=False, is_fd=k % 2 == 0,
                             bitrate_switch=k % 2 == 0))
    tap.flush_log()
    assert tap.logged == 200 and tap.log_error is None
    tap.shutdown()
    inner.shutdown()
    files = sorted(tmp_path.glob("run*.log"))
    assert len(files) > 1  # rotated by size
    frames = [f for p in files for f in read_log(p)]
    assert len(frames) == 200
    stamps = sorted(f.timestamp for f in frames)
    assert stamps[0] == pytest.approx(100.0) and stamps[-1] == pytest.approx(100.199)  # the given clock
    assert sum(f.is_fd for f in frames) == 100


def test_a_full_disk_stops_the_log_not_the_run(tmp_path, capsys):
    full = tmp_path / "full.log"
    full.symlink_to("/dev/full")
    rc = main(["hil", str(CONFIGS / "planar.toml"), "--periods", "1", "--ramp-periods", "1", "--can-log", str(full),
               "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["completed"]
    assert out["can_log"]["error"] and "space" in out["can_log"]["error"].lower()


def test_a_lockstep_log_carries_simulated_time(tmp_path, capsys):
    log = tmp_path / "hil.log"
    rc = main(["hil", str(CONFIGS / "planar.toml"), "--periods", "1", "--ramp-periods", "1", "--can-log", str(log),
               "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    frames = read_log(log)
    cmds = [f.timestamp for f in frames if f.arbitration_id == 0x10]
    # SYNCs 1 ms apart on the simulated clock, from near 0 (not the host's epoch, nor its speed)
    assert cmds[0] < 10.0
    gaps = [b - a for a, b in zip(cmds, cmds[1:])]
    assert sorted(gaps)[len(gaps) // 2] == pytest.approx(1e-3, abs=1e-6)
    assert out["simulated_s"] == pytest.approx(cmds[-1] - cmds[0], abs=0.01)
