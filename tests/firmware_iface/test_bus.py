"""Controller (BusMaster) against node logic over a real python-can bus:
virtual always, SocketCAN vcan where available (the VM lane requires it)."""

import json
import subprocess
import sys
import threading
import time

import can
import pytest

from cableloop.firmware_iface.canlog import TapBus, read_log
from cableloop.firmware_iface.frames import make_cmd, make_feedback
from cableloop.firmware_iface.master import BusFault, BusMaster
from cableloop.firmware_iface.node import NodeLogic
from cableloop.firmware_iface.states import Fault, Mode, State
from tests.conftest import BACKENDS, ROOT, SOCKETCAN


class NodeServer(threading.Thread):
    """Runs NodeLogic peers on one bus: feedback on each valid CMD, STATUS as due."""

    def __init__(self, bus, ids, command_timeout=0.2):
        super().__init__(daemon=True)
        self.bus = bus
        self.nodes = {i: NodeLogic(i, command_timeout=command_timeout, status_period=0.02) for i in ids}
        self.silent: set[int] = set()
        self.stop_ev = threading.Event()
        for n in self.nodes.values():
            n.boot()

    def run(self):
        while not self.stop_ev.is_set():
            msg = self.bus.recv(timeout=0.002)
            now = time.monotonic()
            for i, n in self.nodes.items():
                if msg is not None and n.on_frame(msg, now) and i not in self.silent:
                    self.bus.send(n.feedback(0.001 * i + n.force_setpoint * 1e-4, 0.002))
                n.tick(now)
                if n.status_due(now) and i not in self.silent:
                    self.bus.send(n.status(now, n.force_setpoint, 0.0))

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop_ev.set()
        self.join(2)


def test_enable_and_cycle(bus_factory):
    ids = [1, 2, 3]
    with NodeServer(bus_factory(), ids) as srv:
        m = BusMaster(bus_factory(), ids, heartbeat_timeout=0.2)
        m.wait_for(lambda: m.all_in(State.READY), 2.0, "nodes READY")
        m.enable()
        m.wait_for(lambda: m.all_in(State.ENABLED), 2.0, "nodes ENABLED")
        complete = 0
        for k in range(200):
            forces = [0.5 * k % 100, -1.0, 2.25]
            m.send_command(m.modes(Mode.FORCE), forces)
            complete += m.collect(time.monotonic() + 0.05)
        assert complete >= 195
        assert srv.nodes[1].force_setpoint == pytest.approx(forces[0])
        assert m.nodes[3].feedback.position == pytest.approx(0.003 + 2.25e-4, abs=1e-6)
        assert sum(m.rejects.values()) == 0
        assert all(sum(n.rejects.values()) == 0 for n in srv.nodes.values())


def test_lost_heartbeat_is_detected(bus_factory):
    with NodeServer(bus_factory(), [1, 2]) as srv:
        m = BusMaster(bus_factory(), [1, 2], heartbeat_timeout=0.1)
        m.wait_for(lambda: m.all_in(State.READY), 2.0, "nodes READY")
        assert m.stale_nodes() == []
        srv.silent.add(2)
        t0 = time.monotonic()
        m.wait_for(lambda: m.stale_nodes() == [2], 2.0, "node 2 to go stale")
        assert time.monotonic() - t0 < 0.1 + 0.2


def test_node_watchdog_over_the_bus(bus_factory):
    with NodeServer(bus_factory(), [1], command_timeout=0.03) as srv:
        m = BusMaster(bus_factory(), [1], heartbeat_timeout=0.5)
        m.wait_for(lambda: m.all_in(State.READY), 2.0, "READY")
        m.enable()
        m.wait_for(lambda: m.all_in(State.ENABLED), 2.0, "ENABLED")
        m.wait_for(lambda: m.all_in(State.FAULT), 1.0, "watchdog fault")  # no CMD sent
        assert m.nodes[1].fault is Fault.COMMAND_TIMEOUT
        assert srv.nodes[1].in_safe_state


def test_rejects_counted_per_reason(bus_factory):
    m = BusMaster(bus_factory(), [1, 2])
    rogue = bus_factory()
    good = make_feedback(1, 1, 0.1, 0.0)
    bad_crc = make_feedback(1, 2, 0.1, 0.0)
    bad_crc.data[2] ^= 0x01
    short = can.Message(arbitration_id=0x102, data=b"\x00\x01", is_extended_id=False)
    for msg in (good, good, bad_crc, short, make_feedback(2, 5, 0.0, 0.0)):
        rogue.send(msg)
    end = time.monotonic() + 1.0
    while time.monotonic() < end and sum(m.rejects.values()) < 3:
        m.drain()
        time.sleep(0.005)
    m.drain()
    assert m.rejects["repeated"] == 1 and m.rejects["crc"] == 1 and m.rejects["dlc"] == 1
    assert m.nodes[2].feedback is not None and m.nodes[1].feedback.position == pytest.approx(0.1)


def test_error_frames_raise_bus_fault():
    class ErrorBus(can.BusABC):
        def __init__(self):
            super().__init__(channel="err")

        def send(self, msg, timeout=None):
            raise can.CanOperationError("Transmit buffer full", error_code=105)

        def _recv_internal(self, timeout):
            return can.Message(is_error_frame=True), False

    bus = ErrorBus()
    m = BusMaster(bus, [1], bus_error_limit=3)
    with pytest.raises(BusFault, match="error frames"):
        for _ in range(5):
            m.handle(bus.recv(0))
    with pytest.raises(BusFault, match="ENOBUFS"):
        for _ in range(5):
            m.send_command([1, 0, 0], [0, 0, 0])
    bus.shutdown()


def test_bus_error_and_tx_failure_limits_are_rates_not_lifetime_totals():
    """10 harmless error frames spread over 2.25 s and two ENOBUFS bursts of 6, 2 s apart: within
    a limit of 10 per second no fault; 11 within one second is one."""
    now = [0.0]

    class FlakyBus(can.BusABC):
        def __init__(self):
            super().__init__(channel="flaky")
            self.full = False

        def send(self, msg, timeout=None):
            if self.full:
                raise can.CanOperationError("Transmit buffer full", error_code=105)

        def _recv_internal(self, timeout):
            return None, False

    bus = FlakyBus()
    m = BusMaster(bus, [1], clock=lambda: now[0], bus_error_limit=10, bus_error_window=1.0)
    for k in range(10):
        now[0] = 0.25 * k
        m.handle(can.Message(is_error_frame=True))
    for burst_at in (3.0, 5.0):
        now[0] = burst_at
        bus.full = True
        for _ in range(6):
            m.send_command([1, 0, 0], [0, 0, 0])
        bus.full = False
    assert m.bus_errors == 10 and m.tx_failures == 12  # the totals are still reported
    now[0] = 10.0
    with pytest.raises(BusFault, match="11 CAN error frames within 1 s"):
        for _ in range(11):
            m.handle(can.Message(is_error_frame=True))
    bus.shutdown()


def test_can_log_roundtrip_and_decode(bus_factory, tmp_path, capsys):
    log = tmp_path / "run.log"
    other = bus_factory()
    with TapBus(bus_factory(), log) as tap:
        tap.send(make_cmd(1, [1, 1, 0], [1.0, 2.0, 0.0]))
        other.send(make_feedback(1, 1, 0.01, 0.002))
        assert tap.recv(1.0) is not None
    msgs = read_log(log)
    assert [m.arbitration_id for m in msgs] == [0x010, 0x101]
    argv = ["can", "decode", str(log), "--json"]
    if bus_factory.backend == "virtual":  # the command as a user runs it
        r = subprocess.run([sys.executable, "-m", "cableloop", *argv], capture_output=True, text=True, cwd=ROOT)
        assert r.returncode == 0, r.stderr[-2000:]
        out = r.stdout
    else:  # the capture is SocketCAN's part; the decoding in this process (a process start under TCG: ~20 s)
        from cableloop.cli import main

        assert main(argv) == 0
        out = capsys.readouterr().out
    lines = [json.loads(x) for x in out.splitlines()]
    assert lines[1]["frame"] == "Feedback" and lines[1]["position"] == pytest.approx(0.01)


def test_bus_off_and_error_passive_are_surfaced():
    m = BusMaster(can.Bus(interface="virtual", channel="errstate"), [1])
    m.handle(can.Message(is_error_frame=True, arbitration_id=0x004, data=bytes([0, 0x20, 0, 0, 0, 0, 0, 0])))
    assert m.error_passive
    with pytest.raises(BusFault, match="bus-off"):
        m.handle(can.Message(is_error_frame=True, arbitration_id=0x040, data=bytes(8)))
    m.bus.shutdown()


@pytest.mark.parametrize("backend", BACKENDS)
def test_fd_config_sends_fd_frames_on_the_bus(backend):
    """``[can] fd = true``: the controller's and the nodes' frames go out as CAN FD (with bit-rate
    switch), and a CAN FD reader on the same bus receives them as such (SocketCAN: vcan with
    mtu 72 in the VM lane)."""
    from cableloop.config import CanSection
    from cableloop.firmware_iface.bus import open_link

    if backend == "virtual":
        sec = CanSection(interface="virtual", channel=f"fd-{backend}-{time.monotonic_ns()}", fd=True)
        reader = can.Bus(interface="virtual", channel=sec.channel)
    else:
        sec = CanSection(interface="socketcan", channel=SOCKETCAN, fd=True)
        reader = can.Bus(interface="socketcan", channel=SOCKETCAN, fd=True)
    link = open_link(sec)
    try:
        assert link.fd
        m = BusMaster(link.bus, [1, 2], fd=link.fd)
        m.send_command([1, 1], [2.5, -2.5])
        got = reader.recv(timeout=2.0)
        while got is not None and got.arbitration_id != 0x010:
            got = reader.recv(timeout=2.0)
        assert got is not None and got.is_fd and got.bitrate_switch
        assert make_cmd(m._cmd_counter, [1, 1, 0], [2.5, -2.5, 0.0]).data == got.data[:8]
    finally:
        link.bus.shutdown()
        reader.shutdown()
