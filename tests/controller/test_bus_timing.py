"""A cycle whose CMD and FB frames cannot be on the wire within the feedback wait is refused
before the bus opens; a rehearsal on a bus without a wire only warns."""

import json

import pytest

import cableloop.app.run
from cableloop.app import compose
from cableloop.cli import main
from tests.conftest import CONFIGS


def _at(tmp_path, name: str, rate: float):
    text = (CONFIGS / f"{name}.toml").read_text()
    assert text.count("rate = 1000.0") == 1
    path = tmp_path / f"{name}_{rate:g}.toml"
    path.write_text(text.replace("rate = 1000.0", f"rate = {rate}"))
    return path


@pytest.fixture(autouse=True)
def no_interface_rates(monkeypatch):
    """``can0`` here is a name, not this machine's interface (were there one): its bit rates are the
    config's unless a test says what ``ip link`` reports."""
    from cableloop.app import checks

    monkeypatch.setattr(checks, "socketcan_bit_rates", lambda ch: None)


@pytest.fixture
def opened(monkeypatch):
    """What the run opened or changed: the bus, SCHED_FIFO."""
    seen: list = []
    monkeypatch.setattr(cableloop.app.run, "open_link", lambda *a, **k: seen.append(a))
    monkeypatch.setattr(cableloop.app.run, "apply_realtime", lambda *a, **k: seen.append("fifo") or [])
    return seen


def test_a_cycle_that_cannot_fit_on_the_wire_is_refused_before_the_bus_opens(capsys, tmp_path, opened):
    # planar at 2 kHz on 1 Mbit/s classic CAN: CMD (8 bytes) + 2 FB (6 bytes) are at least
    # 111 + 2·95 = 301 bits = 301 µs, the feedback wait 0.6 · 500 µs = 300 µs
    path = _at(tmp_path, "planar", 2000.0)
    rc = main(["run", str(path), "-i", "socketcan", "-c", "can0", "--periods", "1", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 2 and out["exit_code"] == 2
    assert out["error"].startswith("[control] rate:") and "301-500 µs" in out["error"] and "300 µs" in out["error"]
    assert opened == []  # neither the bus nor SCHED_FIFO
    assert main(["run", str(path), "-i", "socketcan", "-c", "can0", "--dry-run"]) == 2
    assert "every cycle's feedback would come late" in capsys.readouterr().err


def test_the_same_cycle_fits_at_the_next_bit_rate_or_on_can_fd(capsys, tmp_path):
    path = _at(tmp_path, "planar", 2000.0)
    assert main(["run", str(path), "-i", "socketcan", "-c", "can0", "--bitrate", "2000000", "--dry-run"]) == 0
    assert main(["run", str(path), "-i", "socketcan", "-c", "can0", "--fd", "--data-bitrate", "5000000",
                 "--dry-run"]) == 0
    assert "bus timing" not in capsys.readouterr().err


def test_a_rehearsal_without_a_wire_warns_of_it(capsys, tmp_path):
    path = _at(tmp_path, "planar", 2000.0)
    assert main(["run", str(path), "--dry-run"]) == 0  # the in-process virtual bus
    err = capsys.readouterr().err
    assert "on a wire every cycle's feedback would come late (virtual has no bit timing" in err


def test_a_worst_case_that_does_not_fit_is_said(capsys):
    # spatial at 1 kHz: 135 (a STATUS in the way) + 135 + 3·115 = 615 µs worst case > 600 µs
    assert main(["run", str(CONFIGS / "spatial.toml"), "-i", "pcan", "-c", "PCAN_USBBUS1", "--dry-run"]) == 0
    err = capsys.readouterr().err
    assert "396-615 µs" in err and "some cycles' feedback can come late" in err
    assert main(["run", str(CONFIGS / "planar.toml"), "-i", "pcan", "-c", "PCAN_USBBUS1", "--dry-run"]) == 0
    assert "bus timing" not in capsys.readouterr().err  # planar: 500 µs at most


def test_on_socketcan_the_interfaces_own_bit_rate_counts(capsys, tmp_path, monkeypatch, opened):
    from cableloop.app import checks
    from cableloop.firmware_iface.bus import BitRates

    monkeypatch.setattr(checks, "socketcan_bit_rates", lambda ch: BitRates(250_000, False, None))
    # planar at 1 kHz fits at the config's 1 Mbit/s (301 µs), not at can0's 250 kbit/s (1204 µs)
    rc = main(["run", str(CONFIGS / "planar.toml"), "-i", "socketcan", "-c", "can0", "--periods", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and opened == []
    assert "1204-2000 µs on 0.25 Mbit/s classic CAN" in err and "can0 runs at 0.25 Mbit/s (ip link)" in err
    assert "ip link set can0 type can bitrate" in err
    # planar at 2 kHz: refused at the config's 1 Mbit/s, accepted on an interface at 2 Mbit/s (150.5 µs)
    monkeypatch.setattr(checks, "socketcan_bit_rates", lambda ch: BitRates(2_000_000, False, None))
    cfg = compose.load(_at(tmp_path, "planar", 2000.0)).cfg
    t = checks.check_bus_timing(cfg, 2, None, "socketcan", "can0")
    assert (t.bitrate, t.bitrate_from, t.least_us) == (2_000_000, "ip link", pytest.approx(150.5))
    assert t.warning.startswith("the config says 1 Mbit/s, can0 runs at 2 Mbit/s (ip link)")


CAN_JSON = ('[{"ifname":"can0","linkinfo":{"info_kind":"can","info_data":{"ctrlmode":%s,"state":"ERROR-ACTIVE",'
            '"bittiming":{"bitrate":%d,"sample_point":"0.875"}%s}}}]')


@pytest.mark.parametrize("stdout,rc,expect", [
    (CAN_JSON % ('["BERR-REPORTING"]', 500000, ""), 0, (500000, False, None)),
    (CAN_JSON % ('["FD"]', 1000000, ',"data_bittiming":{"bitrate":5000000}'), 0, (1000000, True, 5000000)),
    ('[{"ifname":"vcan0","linkinfo":{"info_kind":"vcan"}}]', 0, None),
    ('[{"ifname":"can0","linkinfo":{"info_kind":"can","info_data":{"ctrlmode":[]}}}]', 0, None),  # interface down
    ("not json", 0, None),
    ("", 1, None),  # Device "can9" does not exist
])
def test_socketcan_bit_rates_from_ip_link(stdout, rc, expect):
    import subprocess

    from cableloop.firmware_iface.bus import socketcan_bit_rates

    def run(cmd, **kw):
        assert cmd == ["ip", "-details", "-json", "link", "show", "dev", "can0"]
        return subprocess.CompletedProcess(cmd, rc, stdout, "")

    got = socketcan_bit_rates("can0", run)
    assert (None if got is None else (got.bitrate, got.fd, got.data_bitrate)) == expect


def test_socketcan_bit_rates_of_an_interface_that_is_not_can():
    from cableloop.firmware_iface.bus import socketcan_bit_rates

    def missing(cmd, **kw):
        raise FileNotFoundError(cmd[0])

    assert socketcan_bit_rates("lo") is None  # this machine's `ip`, a loopback: no CAN bit timing
    assert socketcan_bit_rates("can0", missing) is None  # no `ip` at all


def test_the_realtime_driver_times_each_cycles_feedback():
    """SYNC handed to the bus → the last FB read, on the master's clock, for the cycles whose feedback
    all came; the wait it gives ``collect`` is ``feedback_wait`` after the SYNC."""
    from types import SimpleNamespace

    from cableloop.controller.session import RealtimeDriver

    class Master:
        def __init__(self):
            self.t, self.deadlines = 10.0, []
            self.answers = iter([(120e-6, True), (600e-6, False), (340e-6, True)])  # time taken, all came

        def clock(self):
            return self.t

        def collect(self, deadline):
            self.deadlines.append(deadline - self.t)
            took, ok = next(self.answers)
            self.t += took
            return ok

    d = RealtimeDriver(pacer=None, feedback_wait=600e-6)
    ctrl = SimpleNamespace(master=Master())
    for _ in range(3):
        d.exchange(ctrl)
    assert d.feedback_times == pytest.approx([120e-6, 340e-6])
    assert ctrl.master.deadlines == pytest.approx([600e-6] * 3)
