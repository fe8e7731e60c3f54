"""`cableloop sim` and `cableloop run` as separate processes over python-can
udp_multicast, inside a private network namespace (the group never leaves it)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from cableloop.config import load_config
from tests.conftest import CONFIGS, ROOT
from tests.support.stallprobe import StallProbe, Stalls, host_explains

SCRIPT = ROOT / "scripts" / "netns_hil.sh"
BIN = Path(sys.executable).with_name("cableloop")


def _netns_ok() -> bool:
    try:
        return subprocess.run(["unshare", "-n", "true"], capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


pytestmark = pytest.mark.skipif(not _netns_ok(), reason="needs `unshare -n` (root or user namespaces)")


def _run(tmp_path: Path, *extra: str, env: dict[str, str] | None = None) -> tuple[Path, Stalls]:
    """The two-process run of ``scripts/netns_hil.sh`` (its outputs' directory) and the host's
    stalls while it ran (tests/support/stallprobe.py)."""
    out = tmp_path / "out"
    env = {"PATH": "/usr/sbin:/usr/bin:/sbin:/bin", "CABLELOOP_BIN": str(BIN), **(env or {})}
    with StallProbe() as probe:
        p = subprocess.run(["unshare", "-n", "bash", str(SCRIPT), str(out), str(CONFIGS / "planar.toml"), *extra],
                           capture_output=True, text=True, timeout=600, env=env)  # the script's waits bound it
    assert p.returncode == 0, p.stderr
    assert probe.stalls is not None
    print(probe.stalls.summary())
    return out, probe.stalls


HOST_STOPS = ("deadline_misses", "feedback_timeout", "node_fault")
"""the e-stops a host that takes the CPU away can cause (the watchdog only as COMMAND_TIMEOUT)"""
MISS_UNSEEN_S = 0.5e-3
"""s of each missed period allowed to what the loop's run-queue wait does not show (the
hypervisor's stalls of the whole VM, a wait for the GIL behind a preempted thread)"""
MISS_SEEN_SHARE = 0.9
"""the share of the rest of the misses' lost time the run-queue wait must cover: a starved
loop's waits cover it all but a few per cent (the GIL waits grow with the stalls); a loop that
sleeps or computes through its misses covers a third or less"""
SIM_STALL_CYCLES = 20
"""control cycles without feedback a 25 ms stop of the simulator leaves at least (1 kHz; the
rest: the stop's start and end within a cycle, the catch-up's first answers in time)"""
SABOTAGE_SLEEP_S = 5e-3
"""the deliberately slow controller's sleep per cycle: well above what a miss may lose unseen"""


def _host_stop_unexplained(run: dict, sim: dict, stalls: Stalls) -> str | None:
    """Why ``run``'s e-stop is not the host's doing, or None if host stalls explain it: the probe saw
    the host stall, and the loops waited for a CPU at least as long as the stop implies they lost
    (the missed periods' lost time; a feedback timeout its cycles of the simulator's or the
    controller's time; a watchdog stop the node's command_timeout)."""
    cfg = load_config(CONFIGS / "planar.toml")
    est, wait_run, wait_sim = run["estop"], run["run_queue_wait_s"], sim["run_queue_wait_s"]
    why = (f"{est['reason']}: {stalls.summary()}; run-queue wait run {wait_run} s, sim {wait_sim} s; "
           f"{run['deadline_misses']} misses in {run['cycles']} cycles; timing {json.dumps(run.get('timing'))}")
    reason = est["reason"]
    if reason == "innovation" and est.get("overtook") in HOST_STOPS:
        # the estimate lost (every node's readings refused) while a host-caused stop ran the
        # plan down through further stalls: judged as the stop under way
        reason = est["overtook"]
    if reason not in HOST_STOPS or reason == "node_fault" and "COMMAND_TIMEOUT" not in est["detail"]:
        return f"not a stop a host causes: {est}"
    # the time the misses lost (Σ period - T over the missed periods; at least 2·T a miss where
    # the run does not say) is covered by the loop's run-queue wait over the run
    excess = run.get("deadline_miss_excess_s")
    lost = excess - MISS_UNSEEN_S * run["deadline_misses"] if excess is not None else run["deadline_misses"] * 2e-3
    if not host_explains(stalls, wait_run, MISS_SEEN_SHARE * lost):
        return f"misses the host does not explain ({lost * 1e3:.1f} ms lost): {why}"
    if reason == "feedback_timeout" and not host_explains(
            stalls, max(wait_run, wait_sim or 0.0), cfg.control.feedback_timeout_cycles / cfg.control.rate):
        return f"a feedback timeout the host does not explain: {why}"
    if reason == "node_fault" and not host_explains(stalls, wait_run, cfg.can.command_timeout):
        return f"a watchdog stop the host does not explain: {why}"
    return None


def test_sim_and_run_as_two_processes(tmp_path):
    out, stalls = _run(tmp_path)
    _check_two_process_run(out, stalls)


def _check_two_process_run(out: Path, stalls: Stalls) -> None:
    """What a two-process run must show in every outcome; a safe stop is accepted only where host
    stalls explain it."""
    run = json.loads((out / "run.json").read_text())
    sim = json.loads((out / "sim.json").read_text())
    rc = (out / "run.rc").read_text().strip()
    assert run["bus_timing"]["interface"] == "udp_multicast" and run["bus_timing"]["wire"] is False, run["bus_timing"]
    fb = run["feedback_us"]  # the cycles whose feedback all came, each within what the loop waited (or read after)
    assert fb["wait"] == pytest.approx(run["bus_timing"]["feedback_wait_us"])
    assert fb["cycles"] <= run["cycles"] and (fb["cycles"] == 0 or 0 < fb["p50"] <= fb["max"]), fb
    why = (f"{stalls.summary()}; run-queue wait run {run.get('run_queue_wait_s')} s, "
           f"sim {sim.get('run_queue_wait_s')} s; run timing {json.dumps(run.get('timing'))}")
    if run.get("estop"):
        # A busy host stalls every process now and then: beyond the node watchdog the nodes must
        # end in their safe state (node_fault, COMMAND_TIMEOUT); deadline misses end in a stop to
        # rest; a simulator starved of the CPU leaves the controller without feedback. Each only
        # when host stalls explain it (tests/support/stallprobe.py).
        assert rc == "5", why
        unexplained = _host_stop_unexplained(run, sim, stalls)
        assert unexplained is None, unexplained
        assert set(sim["node_states"].values()) <= {"FAULT", "READY"}, sim["node_states"]
        if run["estop"]["reason"] == "node_fault":
            assert set(sim["node_states"].values()) == {"FAULT"}, sim["node_states"]
            assert "COMMAND_TIMEOUT" in set(sim["node_faults"].values()), sim["node_faults"]
        assert sim["slack_events"] == 0 or run["timing"]["period_max_us"] > 3000.0, why
        return
    # 0: completed; 6: a process stall made the tension guard (correctly, conservatively) run the
    # plan down to a stop. Either way: no e-stop, nodes back in READY.
    assert rc in ("0", "6"), (out / "run.err").read_text() + why
    assert run["estop"] is None and (run["completed"] or run["guard"]["stopped"])
    assert run["cycles"] == sim["cmds"]  # every SYNC crossed the process boundary and was applied
    # every cycle is timed from its SYNC to its last FB but those the loop saw without all feedback
    assert run["feedback_us"]["cycles"] == run["cycles"] - run["late_feedback_cycles"], (run["feedback_us"], why)
    # the plant's dt from the kernel's time stamps of our own CMDs coming back (the instant the
    # simulator's nodes sample at), every cycle after the first but those a stall of the sender
    # between wake and send leaves without a usable echo interval (under 0.2·T): 1 %, or up to a
    # quarter of the cycles when the probe saw the host stall
    st = run["sync_timing"]
    assert st["clock_cycles"] <= (0.25 if stalls.over(2000) else 0.01) * run["cycles"], (st, why)
    assert set(sim["node_states"].values()) == {"READY"} and set(sim["node_faults"].values()) == {"NONE"}
    # the nodes' watchdog never fired, and the controller's own record of its CMDs agrees
    cfg = load_config(CONFIGS / "planar.toml")
    assert run["command_gap_max_s"] < cfg.can.command_timeout
    # Real time over UDP between two Python processes (the simulator in --mode realtime) on a
    # shared 2-core VM: 5-17 µm RMS (0.003-0.012 % of the amplitude) in quiet runs, up to ~6 %
    # when the machine is busy. The bound says it tracked the motion at all; the 1 % tracking
    # requirement is checked in lockstep (tests/controller/test_hil.py).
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
    # status_period; worst-case stuffing; the echoes of our own frames are not bus traffic. The
    # cycle rate as the log's CMD stamps give it (a busy host stretches periods beyond T).
    from cableloop.firmware_iface.busload import frame_bits

    rate = (len(cmds) - 1) / (cmds[-1].timestamp - cmds[0].timestamp)
    bits = frame_bits(8) + 2 * frame_bits(6) + 2 * frame_bits(8) / (cfg.can.status_period * rate)
    expected = bits * rate / cfg.can.bitrate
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


SABOTAGE = """import os, time
from cableloop.controller import loop
_compute = loop.Controller.compute
def _slow(self):
    time.sleep(float(os.environ["CABLELOOP_TEST_CYCLE_SLEEP"]))
    _compute(self)
loop.Controller.compute = _slow
"""


def test_a_controller_that_is_itself_slow_fails_the_two_process_checks(tmp_path):
    """The checks above accept a safe stop only when the host explains it: a controller that
    sleeps 5 ms in every cycle misses its deadlines asleep, not waiting for a CPU, and the checks
    fail."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(SABOTAGE)
    out, stalls = _run(tmp_path, env={"PYTHONPATH": str(site), "CABLELOOP_TEST_CYCLE_SLEEP": str(SABOTAGE_SLEEP_S)})
    run = json.loads((out / "run.json").read_text())
    print(run["estop"], run["cycles"], run["deadline_misses"], run["run_queue_wait_s"], run["deadline_miss_excess_s"],
          run["deadline_miss_wait_s"], stalls.summary())
    assert run["estop"] is not None, "the sabotage did not slow the controller down"
    with pytest.raises(AssertionError, match="the host does not explain|not a stop a host causes"):
        _check_two_process_run(out, stalls)


def _stopped_before_the_fault(out: Path, stalls: Stalls) -> bool:
    """A run that e-stopped by itself before the test's fault came (a busy host): accepted only
    as a safe end the host explains; True if so (the fault's own checks then do not apply)."""
    text = (out / "run.json").read_text().strip() if (out / "run.json").exists() else ""
    run = json.loads(text) if text else {}
    if not run.get("estop") or run["estop"]["reason"] == "node_fault" and "COMMAND_TIMEOUT" in run["estop"]["detail"]:
        return False
    sim = json.loads((out / "sim.json").read_text())
    unexplained = _host_stop_unexplained(run, sim, stalls)
    assert unexplained is None, unexplained
    assert set(sim["node_states"].values()) <= {"FAULT", "READY"} and sim["slack_events"] == 0, sim
    return True


def test_killed_controller_leaves_nodes_in_watchdog_safe_state(tmp_path):
    out, stalls = _run(tmp_path, "kill")
    if _stopped_before_the_fault(out, stalls):
        return
    sim = json.loads((out / "sim.json").read_text())
    assert sim["cmds"] > 100  # it was running
    assert set(sim["node_states"].values()) == {"FAULT"}
    if set(sim["node_faults"].values()) == {"ESTOP"}:
        # the run e-stopped by itself just before the kill (killed before its summary: only its
        # log says why): accepted as the safe end only for a stop a busy host causes
        m = re.search(r"E-STOP: (\w+):", (out / "run.err").read_text())
        assert m and m.group(1) in HOST_STOPS and stalls.over(2000) >= 1, ((out / "run.err").read_text(), stalls)
        assert sim["slack_events"] == 0, sim
        return
    assert set(sim["node_faults"].values()) == {"COMMAND_TIMEOUT"}


def test_controller_stall_beyond_the_watchdog_ends_in_the_safe_state(tmp_path):
    """The controller process stopped for 0.2 s (4× the node watchdog) mid-run: the nodes
    fault on their own, the controller sees it on resuming and e-stops, exit 5."""
    out, stalls = _run(tmp_path, "stall")
    if _stopped_before_the_fault(out, stalls):
        return
    run = json.loads((out / "run.json").read_text())
    sim = json.loads((out / "sim.json").read_text())
    assert (out / "run.rc").read_text().strip() == "5", (out / "run.err").read_text()
    assert run["estop"]["reason"] == "node_fault" and "COMMAND_TIMEOUT" in run["estop"]["detail"], run["estop"]
    # the stall is in the run's own figures wherever it fell: a period if in the wait for the
    # next cycle; else (in the send, the feedback wait or the compute, the e-stop coming before
    # the next wake) the stopped cycle's wake-to-end time
    t = run["timing"]
    assert max(t["period_max_us"], t["wake_to_end_max_us"]) > 0.2e6 * 0.9, t
    assert run["command_gap_max_s"] > 0.2 * 0.9  # and the CMDs the watchdog missed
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
    out, stalls = _run(tmp_path, "simstall")
    run = json.loads((out / "run.json").read_text())
    sim = json.loads((out / "sim.json").read_text())
    if not run["completed"]:
        # a host stall on top of ours: beyond the feedback timeout or the watchdog, the safe end;
        # deadline misses only as many as the host's stalls explain; or the tension guard's
        # controlled run-down (exit 6), as in test_sim_and_run_as_two_processes
        if run["estop"] is None:
            assert (out / "run.rc").read_text().strip() == "6" and run["guard"]["stopped"], run["guard"]
        else:
            unexplained = _host_stop_unexplained(run, sim, stalls)
            assert unexplained is None, unexplained
        assert sim["slack_events"] == 0 or run["timing"]["period_max_us"] > 3000.0, run["timing"]
        return
    if run["timing"]["period_max_us"] > 20e3:
        pytest.skip(f"the controller itself stalled {run['timing']['period_max_us'] / 1e3:.0f} ms as well")
    info = (run["tracking_rms_rel"], sim["slack_events"], run["late_feedback_cycles"], run["timing"])
    # the stall happened, during the run: a CMD waited through it for its answer
    assert sim["answer_latency_us"]["max"] > 20e3, (sim["answer_latency_us"], info)
    # and the controller ran on through it, cycle after cycle without feedback: 25 cycles, less
    # those a busy host took from the controller itself (its missed periods' time, which it waited
    # for a CPU while the probe saw the host stall)
    short = (SIM_STALL_CYCLES - run["late_feedback_cycles"]) / load_config(CONFIGS / "planar.toml").control.rate
    assert short <= 0.0 or (run["deadline_miss_excess_s"] >= short
                            and host_explains(stalls, run["run_queue_wait_s"], short)), (info, stalls.summary())
    assert run["tracking_rms_rel"]["estimate"] < 0.10, info  # as test_sim_and_run_as_two_processes
    # no slack unless the controller stalled too (a period over 3·T: forces held that long)
    assert sim["slack_events"] == 0 or run["timing"]["period_max_us"] > 3000.0, info
