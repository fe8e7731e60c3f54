"""A cycle whose CMD and FB frames cannot be on the wire within the feedback wait is refused
before the bus opens; a rehearsal on a bus without a wire only warns."""

import json

import pytest

import cableloop.app.run
from cableloop.cli import main
from tests.conftest import CONFIGS


def _at(tmp_path, name: str, rate: float):
    text = (CONFIGS / f"{name}.toml").read_text()
    assert text.count("rate = 1000.0") == 1
    path = tmp_path / f"{name}_{rate:g}.toml"
    path.write_text(text.replace("rate = 1000.0", f"rate = {rate}"))
    return path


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
