"""`cableloop sim` and `cableloop run` as separate processes over python-can
udp_multicast, inside a private network namespace (the group never leaves it)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from cableloop.config import load_config
from tests.conftest import CONFIGS, ROOT

SCRIPT = ROOT / "scripts" / "netns_hil.sh"
BIN = Path(sys.executable).with_name("cableloop")


def _netns_ok() -> bool:
    try:
        return subprocess.run(["unshare", "-n", "true"], capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


pytestmark = pytest.mark.skipif(not _netns_ok(), reason="needs `unshare -n` (root or user namespaces)")


def _run(tmp_path: Path, *extra: str) -> Path:
    out = tmp_path / "out"
    env = {"PATH": "/usr/sbin:/usr/bin:/sbin:/bin", "CABLELOOP_BIN": str(BIN)}
    p = subprocess.run(["unshare", "-n", "bash", str(SCRIPT), str(out), str(CONFIGS / "planar.toml"), *extra],
                       capture_output=True, text=True, timeout=180, env=env)
    assert p.returncode == 0, p.stderr
    return out


def test_sim_and_run_as_two_processes(tmp_path):
    out = _run(tmp_path)
    run = json.loads((out / "run.json").read_text())
    sim = json.loads((out / "sim.json").read_text())
    rc = (out / "run.rc").read_text().strip()
    watchdog = load_config(CONFIGS / "planar.toml").can.command_timeout
    if run.get("estop") and run["timing"]["period_max_us"] * 1e-6 >= watchdog:
        # A shared host stalls every process now and then (60-100 ms seen): a stall
        # longer than the node watchdog must end in the nodes' safe state, and nothing else.
        assert rc == "5" and run["estop"]["reason"] == "node_fault", run["estop"]
        assert "COMMAND_TIMEOUT" in run["estop"]["detail"], run["estop"]
        assert set(sim["node_states"].values()) == {"FAULT"}, sim["node_states"]
        assert "COMMAND_TIMEOUT" in set(sim["node_faults"].values()), sim["node_faults"]
        return
    # 0: completed; 6: a process stall on this shared VM made the tension guard (correctly,
    # conservatively) run the plan down to a stop. Either way: no e-stop, nodes back in READY.
    assert rc in ("0", "6"), (out / "run.err").read_text() + json.dumps(run.get("timing"))
    assert run["estop"] is None and (run["completed"] or run["guard"]["stopped"])
    assert run["cycles"] == sim["cmds"]  # every SYNC crossed the process boundary and was applied
    # the plant's dt from the kernel's time stamps of our own CMDs coming back (the instant the
    # simulator's nodes sample at), every cycle after the first
    assert run["sync_timing"]["bus_echo_cycles"] >= 0.99 * run["cycles"], run["sync_timing"]
    assert set(sim["node_states"].values()) == {"READY"} and set(sim["node_faults"].values()) == {"NONE"}
    # Real time over UDP between two Python processes (the simulator in --mode realtime) on a
    # shared 2-core VM: 5-17 µm RMS (0.003-0.012 % of the amplitude) in 6 runs once the SYNCs
    # were timed by the bus, 17-73 µm before; sessions before saw up to ~6 % when the machine
    # was busy. The bound says it tracked the motion at all; the 1 % tracking requirement is
    # checked in lockstep (tests/controller/test_hil.py).
    if run["completed"]:
        assert run["tracking_rms_rel"]["estimate"] < 0.10
    # Slack at half ω_max only where the loop demonstrably stalled (a period over 3·T: forces
    # held that long are not the plan's): seen once in about ten runs here, the run completing.
    stalled = run["timing"]["period_max_us"] > 3000.0
    assert sim["slack_events"] == 0 or not run["completed"] or stalled, (
        sim["slack_events"], run["timing"], run["deadline_misses"], run["min_predicted_tension"])
    # The CAN log holds every frame once: each CMD as sent (T), never again as received (R):
    # udp_multicast loops a sender's datagrams back to it, and the bus drops that echo.
    from cableloop.firmware_iface.canlog import read_log
    from cableloop.firmware_iface.codec import CMD_ID

    cmds = [m for m in read_log(out / "run.log") if m.arbitration_id == CMD_ID]
    assert len(cmds) == run["cycles"] and not any(m.is_rx for m in cmds)
    # Bus load as the traffic of the run predicts it (independent of the tap's counting):
    # per cycle one CMD (8 B) and an FB (6 B) per node, each node's STATUS (8 B) every
    # status_period; worst-case stuffing. Counting the echoes too made it 0.50 against 0.37.
    from cableloop.firmware_iface.busload import frame_bits

    cfg = load_config(CONFIGS / "planar.toml")
    bits = frame_bits(8) + 2 * frame_bits(6) + 2 * frame_bits(8) / (cfg.can.status_period * cfg.control.rate)
    expected = bits * cfg.control.rate / cfg.can.bitrate
    assert run["bus_load"] == pytest.approx(expected, rel=0.1), (run["bus_load"], expected)
    # --timing-log: one row per cycle; its periods give the summary's percentiles again.
    import csv

    import numpy as np

    rows = list(csv.DictReader(open(out / "timing.csv")))
    assert len(rows) == run["cycles"]
    per = np.array([float(r["period_s"]) for r in rows if r["period_s"]])
    t = np.array([float(r["t_s"]) for r in rows])
    np.testing.assert_allclose(np.diff(t), per, rtol=0, atol=1e-9)  # the starts give the periods again
    assert np.percentile(per, 99) * 1e6 == pytest.approx(run["timing"]["period_p99_us"])
    assert all(float(r["sync_send_s"]) > 0 for r in rows)


def test_killed_controller_leaves_nodes_in_watchdog_safe_state(tmp_path):
    out = _run(tmp_path, "kill")
    sim = json.loads((out / "sim.json").read_text())
    assert sim["cmds"] > 100  # it was running
    assert set(sim["node_states"].values()) == {"FAULT"}
    assert set(sim["node_faults"].values()) == {"COMMAND_TIMEOUT"}


def test_controller_stall_beyond_the_watchdog_ends_in_the_safe_state(tmp_path):
    """The controller process stopped for 0.2 s (4× the node watchdog) mid-run: the nodes
    fault on their own, the controller sees it on resuming and e-stops, exit 5."""
    out = _run(tmp_path, "stall")
    run = json.loads((out / "run.json").read_text())
    sim = json.loads((out / "sim.json").read_text())
    assert (out / "run.rc").read_text().strip() == "5", (out / "run.err").read_text()
    assert run["estop"]["reason"] == "node_fault" and "COMMAND_TIMEOUT" in run["estop"]["detail"], run["estop"]
    # the stall is in the run's own figures: a period if it fell in the wait for the next
    # cycle; else (in the send or the feedback wait, the e-stop coming before the next wake)
    # the cycle's wake-to-compute time (a CI run failed on the period alone: 2.5 ms max)
    t = run["timing"]
    assert max(t["period_max_us"], t["wake_to_compute_max_us"]) > 0.2e6 * 0.9, t
    assert set(sim["node_states"].values()) == {"FAULT"}
    assert set(sim["node_faults"].values()) == {"COMMAND_TIMEOUT"}


def test_simulator_stall_is_caught_up_like_hardware(tmp_path):
    """The simulator process stopped 25 ms mid-run (the VM does this): the SYNCs that reach
    its socket meanwhile are handled at their RX instants on resume, so the plant is what
    hardware would have done, and the controller, 25 cycles without feedback, tracks on.
    A plant that instead ran the physics to the resume instant on the last forces (coasting
    through the stall) shows 1.4-6.7 % RMS of the amplitude and slack events; handled at their
    RX instants it is 0.02-0.14 % and none. This end-to-end check sees the difference only when
    the stall lands in an idle wait, and the VM's own stalls of the controller process make as
    much error now and then, so the bounds here are the two-process run's (below); the
    deterministic test is tests/hil_sim/test_sim.py (a stall inside an idle wait)."""
    out = _run(tmp_path, "simstall")
    run = json.loads((out / "run.json").read_text())
    sim = json.loads((out / "sim.json").read_text())
    if not run["completed"]:
        # a VM stall on top of ours beyond the feedback timeout or the watchdog: the safe end
        assert run["estop"]["reason"] in ("feedback_timeout", "node_fault"), run["estop"]
        return
    if run["timing"]["period_max_us"] > 20e3:
        pytest.skip(f"the controller itself stalled {run['timing']['period_max_us'] / 1e3:.0f} ms as well")
    assert run["late_feedback_cycles"] >= 20  # the stall happened, during the run
    info = (run["tracking_rms_rel"], sim["slack_events"], run["late_feedback_cycles"], run["timing"])
    assert run["tracking_rms_rel"]["estimate"] < 0.10, info  # as test_sim_and_run_as_two_processes
    # no slack unless the controller stalled too (a period over 3·T: forces held that long)
    assert sim["slack_events"] == 0 or run["timing"]["period_max_us"] > 3000.0, info
