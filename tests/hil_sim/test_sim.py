"""The simulator as a peer on a real python-can bus, driven through BusMaster."""

import dataclasses
import subprocess
import sys
import time

import numpy as np
import pytest

from cableloop.app import compose
from cableloop.config import load_config
from cableloop.firmware_iface.frames import make_cmd
from cableloop.firmware_iface.master import BusMaster
from cableloop.firmware_iface.states import Fault, Mode, State
from cableloop.hil_sim.sim import Simulator
from tests.conftest import CONFIGS, ROOT, frictionless


def setup(bus_factory, faults=(), **sim_overrides):
    cfg = load_config(CONFIGS / "planar.toml")
    if sim_overrides:
        cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, **sim_overrides))
    sim = compose.simulator(compose.build(cfg), bus_factory(), extra_faults=faults)
    m = BusMaster(bus_factory(), [1, 2], heartbeat_timeout=0.5)
    return cfg, sim, m


def pump(sim, m, until, timeout=2.0):
    end = time.monotonic() + timeout
    while not until():
        assert time.monotonic() < end, "timed out"
        sim.step(0.0)
        m.drain()
        time.sleep(0.0005)


def enable(sim, m):
    pump(sim, m, lambda: m.all_in(State.READY))
    m.enable()
    pump(sim, m, lambda: m.all_in(State.ENABLED))


def cycle(sim, m, forces, k=1):
    for _ in range(k):
        m.send_command(m.modes(Mode.FORCE), forces)
        pump(sim, m, lambda: all(v.feedback_cycle == m.cycle for v in m.nodes.values()))


@pytest.mark.usefixtures("node_impl")
def test_lockstep_holds_static_pose(bus_factory):
    cfg, sim, m = setup(bus_factory, noise_lm=0.0, noise_delta=0.0)
    enable(sim, m)
    cycle(sim, m, [0.0, 0.0])
    t1 = sim.truth().t
    cycle(sim, m, [0.0, 0.0], k=199)  # fm = 0 holds the reference (symmetry)
    tr = sim.truth()
    assert tr.t - t1 == pytest.approx(0.199, abs=1e-9)  # one control period per CMD, lockstep
    assert np.linalg.norm(tr.p) < 1e-6 and tr.slack_events == 0
    assert m.nodes[1].feedback.position == pytest.approx(0.0, abs=1e-6)


def test_force_moves_the_end_effector(bus_factory):
    cfg, sim, m = setup(bus_factory)
    enable(sim, m)
    cycle(sim, m, [2.0, 0.0], k=100)
    assert abs(sim.truth().p[0]) + abs(sim.truth().p[1]) > 1e-3
    assert m.nodes[1].feedback.position == pytest.approx(sim.truth().lm[0], abs=2e-5)


@pytest.mark.usefixtures("node_impl")
def test_dead_controller_trips_watchdog_in_lockstep(bus_factory):
    cfg, sim, m = setup(bus_factory)
    enable(sim, m)
    cycle(sim, m, [1.0, 0.0], k=5)
    pump(sim, m, lambda: m.all_in(State.FAULT), timeout=1.0)
    assert all(n.fault is Fault.COMMAND_TIMEOUT for n in sim.nodes)
    assert all(n.in_safe_state for n in sim.nodes) and all(sim.plant.hold == 1)


@pytest.mark.usefixtures("node_impl")
def test_corrupted_command_is_never_applied(bus_factory):
    cfg, sim, m = setup(bus_factory)
    enable(sim, m)
    cycle(sim, m, [1.0, -1.0], k=3)
    bad = make_cmd(9, [1, 1, 0], [50.0, 50.0, 0.0])
    bad.data[5] ^= 0x04
    rogue = bus_factory()
    rogue.send(bad)
    pump(sim, m, lambda: sum(sim.nodes[0].rejects.values()) >= 1)
    assert sim.nodes[0].force_setpoint == pytest.approx(1.0)
    assert sim.nodes[0].rejects["crc"] == 1


@pytest.mark.usefixtures("node_impl")
def test_estop_puts_every_node_in_safe_state(bus_factory):
    cfg, sim, m = setup(bus_factory)
    enable(sim, m)
    cycle(sim, m, [1.0, 1.0], k=3)
    m.estop()
    pump(sim, m, lambda: m.all_in(State.FAULT))
    assert all(v.fault is Fault.ESTOP for v in m.nodes.values()) and all(sim.plant.hold == 1)


@pytest.mark.usefixtures("node_impl")
def test_silent_node_is_detected(bus_factory):
    cfg, sim, m = setup(bus_factory, faults=("silent:node=2,at=0.05",))
    enable(sim, m)
    m.heartbeat_timeout = 0.1
    for _ in range(120):
        m.send_command(m.modes(Mode.FORCE), [0.0, 0.0])
        for _ in range(3):
            sim.step(0.0)
        m.drain()
    assert m.nodes[2].feedback_cycle < m.cycle - 50
    assert m.nodes[1].feedback_cycle == m.cycle


@pytest.mark.usefixtures("node_impl")
def test_broken_cable_goes_slack(bus_factory):
    cfg, sim, m = setup(bus_factory, faults=("break:cable=a1,at=0.02",))
    enable(sim, m)
    cycle(sim, m, [0.0, 0.0], k=60)
    assert sim.truth().slack_events == 0  # broken is not slack: it carries nothing, counted apart
    assert sim.truth().tension_a[0] == 0.0
    assert np.linalg.norm(sim.truth().p) > 1e-3  # and the end-effector is pulled away


@pytest.mark.parametrize("args,match", [
    (["--fault", "drop:rate=7"], "rate expected"),
    (["--mode", "fast"], "invalid choice"),
])
def test_sim_cli_bad_input(args, match):
    r = subprocess.run([sys.executable, "-m", "cableloop", "sim", str(CONFIGS / "planar.toml"), *args],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and match in r.stderr


def test_delayed_frames_follow_simulated_time_in_lockstep(bus_factory):
    """``delay`` holds a frame back ``by`` seconds of the simulator's time: in lockstep that is
    simulated time, so with a 2.5 ms delay at 1 kHz the FB of SYNC k always goes out while
    SYNC k+3 is handled (its release time falls between k+2 and k+3), however slow or fast
    the wall clock runs (deterministic runs)."""
    cfg, sim, m = setup(bus_factory, faults=("delay:rate=1.0,by=0.0025",))
    enable(sim, m)
    arrivals: dict[int, int] = {}  # FB1 Counter -> the SYNC (master cycle) it arrived after
    for k in range(1, 13):
        m.send_command(m.modes(Mode.FORCE), [0.0, 0.0])
        while sim.step(0.0):
            pass
        if k % 3 == 0:
            time.sleep(0.01)  # wall time must not matter
        while (msg := m.bus.recv(0.0)) is not None:
            m.handle(msg)
            if msg.arbitration_id == 0x101:
                arrivals.setdefault(msg.data[1] & 0xF, m.cycle)
    # the CMD Counter is the master's cycle mod 16 (nothing else sends CMDs here)
    sent = {c: next(k for k in range(m.cycle - 11, m.cycle + 1) if k % 16 == c) for c in arrivals}
    lag = {c: arrivals[c] - sent[c] for c in arrivals}
    assert len(lag) >= 8 and set(lag.values()) == {3}, lag
    assert sim.stats.delayed > 0 and m.late_feedback > 0


@pytest.mark.usefixtures("node_impl")
def test_stalled_node_sends_its_backlog_in_order_before_anything_newer(bus_factory):
    """``burst`` holds node 1's frames from ``at`` for ``duration`` (simulated time in
    lockstep), then sends them in their order, ahead of the first answer after the stall;
    node 2 is not affected."""
    cfg, sim, m = setup(bus_factory, faults=("burst:node=1,at=0.02,duration=0.02",))
    enable(sim, m)
    t_stall = None
    order: list[tuple[int, int]] = []  # (cycle it arrived after, FB1 Counter)
    fb2_missing = 0
    for _ in range(60):
        m.send_command(m.modes(Mode.FORCE), [0.0, 0.0])
        while sim.step(0.0):
            pass
        if t_stall is None and sim.plant.t >= 0.02:
            t_stall = m.cycle
        got2 = False
        while (msg := m.bus.recv(0.0)) is not None:
            m.handle(msg)
            if msg.arbitration_id == 0x101:
                order.append((m.cycle, msg.data[1] & 0xF))
            got2 |= msg.arbitration_id == 0x102
        fb2_missing += not got2
    assert t_stall is not None and fb2_missing == 0
    counters = [c for _, c in order]
    assert all((b - a) % 16 == 1 for a, b in zip(counters, counters[1:])), counters  # none lost, in order
    per_cycle = [sum(1 for k, _ in order if k == j) for j in range(m.cycle - 59, m.cycle + 1)]
    assert max(per_cycle) >= 20 and per_cycle.count(0) >= 19  # held ~20 cycles, then one burst
    assert sim.stats.delayed >= 20


def _coasting_realtime_sim(bus, wall: list[float], xd: np.ndarray) -> Simulator:
    """A realtime simulator on the fake clock ``wall`` (s), noise-free sensors, carriages
    coasting at ``xd`` (m/s) with no force: the nodes' inputs are applied first (not enabled:
    hold), so no frame changes them, then the carriages are freed (without friction: they coast)."""
    cfg = frictionless(load_config(CONFIGS / "planar.toml"))
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, noise_lm=0.0, noise_delta=0.0,
                                                            encoder_resolution=1e-9))
    sim = compose.simulator(compose.build(cfg), bus, mode="realtime", clock=lambda: wall[0])
    sim._wall0 = wall[0]
    n = sim.mech.n
    sim.plant.set_state(sim.plant.p.copy(), np.zeros(2), sim.plant.x.copy(), xd, sim.plant.h.copy(), np.zeros(n))
    sim._apply_plant_inputs()
    sim.plant.hold[:] = 0
    return sim


def _fb_positions(bus) -> dict[int, list[float]]:
    """``lm`` of every FB frame queued on ``bus``, per node, in order."""
    from cableloop.firmware_iface.frames import parse

    got: dict[int, list[float]] = {1: [], 2: []}
    while (m := bus.recv(0.0)) is not None:
        if 0x100 < m.arbitration_id <= 0x102:
            got[m.arbitration_id - 0x100].append(parse(m).position)
    return got


def test_realtime_nodes_sample_at_reception_not_at_the_physics_grid():
    """Real time: the physics stands on whole steps (0.1 ms), a SYNC arrives in between; the
    nodes' sample is the state at the reception instant (first order), as RX-interrupt
    firmware samples, not the state up to half a step away."""
    import can

    wall = [100.0]
    xd = np.array([0.3, -0.2])
    with can.Bus(interface="virtual", channel="rt-sample") as b1, can.Bus(interface="virtual",
                                                                          channel="rt-sample") as b2:
        sim = _coasting_realtime_sim(b1, wall, xd)
        dt = sim.plant.params.dt
        x0 = sim.plant.x.copy()
        wall[0] += 0.4 * dt  # the SYNC arrives 0.4 step after the physics' last step
        msg = make_cmd(1, [0, 0, 0], [0.0, 0.0, 0.0])
        msg.timestamp = 0.0  # no kernel RX timestamp: only the grid offset applies
        sim._handle(msg)
        assert sim.plant.t == 0.0  # round(0.4) = 0 steps: the physics did not move
        got = _fb_positions(b2)
    lm = [got[i][0] for i in (1, 2)]
    np.testing.assert_allclose(lm, x0 + 0.4 * dt * xd, atol=2e-6)  # DBC resolution 1 µm
    assert abs(lm[0] - x0[0]) > 5e-6  # and not the grid state


def test_realtime_stalled_simulator_catches_up_frame_by_frame():
    """Real time: the simulator process stalls 10.5 ms while 10 SYNCs reach the kernel 1 ms
    apart. On resume each is handled at its kernel RX instant: the nodes' samples are the
    carriage positions at those instants (a copy of the plant advanced to each, sampled
    directly), not 10 copies of the state at the resume (what sampling at "now" gave, for
    the frames over 5 ms old)."""
    import copy

    import can

    wall = [100.0]
    with can.Bus(interface="virtual", channel="rt-stall") as b1, can.Bus(interface="virtual",
                                                                         channel="rt-stall") as b2:
        sim = _coasting_realtime_sim(b1, wall, np.array([0.05, -0.03]))
        ref = copy.deepcopy(sim.plant)
        wall[0] += 0.0105  # the process resumes 10.5 ms after the physics' last step
        rx = [0.001 * (k + 1) for k in range(10)]  # s after that step: the kernel RX instants
        want = []
        for k, t in enumerate(rx):
            ref.advance(t - ref.t)
            want.append(ref.x.copy())
            msg = make_cmd(k + 1, [0, 0, 0], [0.0, 0.0, 0.0])
            msg.timestamp = time.time() - (0.0105 - t)
            sim._handle(msg)
        got = _fb_positions(b2)
    want = np.array(want)
    assert np.ptp(want[:, 0]) > 1e-4  # the carriages moved: sampling instants matter here
    for i in (1, 2):
        # 2 µm: the wall time between stamping and handling a frame (µs) × ẋ, the DBC's 1 µm
        np.testing.assert_allclose(got[i], want[:, i - 1], atol=2e-6)
    assert sim.plant.t == pytest.approx(rx[-1], abs=sim.plant.params.dt)


class _StallInsideRecv:
    """The simulator's bus, but the process stalls ``stall`` s inside the next recv() that
    finds nothing (a SIGSTOP or VM stall while waiting); meanwhile ``frames`` (message, s
    before the resume it reached the kernel) arrive, handed out by the following calls,
    stamped as the kernel would have (on the wall clock, at hand-out: no real time lost)."""

    def __init__(self, bus, wall: list[float], stall: float, frames: list) -> None:
        self.bus, self.wall, self.stall, self.frames = bus, wall, stall, list(frames)

    def recv(self, timeout=None):
        if self.stall:
            self.wall[0] += self.stall
            self.stall = 0.0
            return None
        if not self.frames:
            return None
        msg, ago = self.frames.pop(0)
        msg.timestamp = time.time() - ago
        return msg

    def send(self, msg, timeout=None):
        self.bus.send(msg, timeout)


def test_realtime_stall_inside_an_idle_wait_does_not_run_the_physics_past_queued_frames():
    """The process stalls 20.5 ms inside an idle recv() while 20 SYNCs reach the kernel 1 ms
    apart. The idle step must not run the physics to the resume instant (the plant would
    coast the whole stall on the old forces and the SYNCs be sampled there): each is
    handled at its RX instant (a copy of the plant advanced to each), as without the wait."""
    import copy

    import can

    wall = [100.0]
    with can.Bus(interface="virtual", channel="rt-idle-stall") as b1, can.Bus(interface="virtual",
                                                                              channel="rt-idle-stall") as b2:
        sim = _coasting_realtime_sim(b1, wall, np.array([0.05, -0.03]))
        ref = copy.deepcopy(sim.plant)
        rx = [0.001 * (k + 1) for k in range(20)]
        frames = []
        for k, t in enumerate(rx):
            frames.append((make_cmd(k + 1, [0, 0, 0], [0.0, 0.0, 0.0]), 0.0205 - t))
        sim.bus = _StallInsideRecv(b1, wall, 0.0205, frames)
        assert not sim.step(0.0)  # the stalled wait: nothing
        while sim.step(0.0):
            pass
        got = _fb_positions(b2)
    want = []
    for t in rx:
        ref.advance(t - ref.t)
        want.append(ref.x.copy())
    want = np.array(want)
    assert np.ptp(want[:, 0]) > 5e-4
    for i in (1, 2):
        np.testing.assert_allclose(got[i], want[:, i - 1], atol=2e-6)
