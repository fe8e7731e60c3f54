"""The control cycle: SYNC (= CMD), collect, estimate, compute, command.

One :class:`Controller` per run. Each cycle ``k`` (period ``T``):

1. :meth:`sync` sends the CMD with the forces computed in cycle ``k-1``; it is
   the nodes' SYNC: they apply it and sample ``lm``, ``δ`` at once.
2. The driver collects the FBn frames (:meth:`BusMaster.collect`).
3. :meth:`compute`: health checks; EKF predict over ``[t_{k-1}, t_k]`` with the
   forces applied there (CMD ``k-1``) and update with the feedback that
   arrived; the plan at the next SYNC (time-scaled by the tension guard);
   ``fm = fm_ff + Bm (kp e + kd ė)``: Eq. 11 for the planned motion plus the
   error through ``Bm = ∂fm/∂p̈`` of Eq. 11 (computed-torque style) at the
   state predicted for ``t_{k+1}``; the predicted cable forces (Eq. 10) feed
   the guard; forces are limited to ``force_limit`` (counted).

Drivers (:mod:`cableloop.controller.session`): a wall clock and a Pacer on
hardware, or a simulator pumped between sync and collect in HIL. Everything on the
cycle's path uses :class:`PointModel` (µs).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cableloop.config import ControlSection, per_actuator
from cableloop.controller.estimator import CableEKF
from cableloop.controller.law import CorrectionShaping, control_law, ekf_and_law
from cableloop.controller.safety import EstopReason, SafetyStop, TensionGuard, WindowCount
from cableloop.controller.timing import CycleStats
from cableloop.controller.trajectory import Trajectory, Triple, sample1, sample2
from cableloop.firmware_iface.e2e import E2E_REASONS
from cableloop.firmware_iface.master import BusMaster
from cableloop.firmware_iface.states import Fault, Mode, State
from cableloop.mechanism.cable_mode import cable_mode
from cableloop.mechanism.fast import PointModel, friction_table
from cableloop.mechanism.geometry import Mechanism
from cableloop.mechanism.kinematics import forward

__all__ = ["Controller", "CycleRecord", "CycleSnapshot", "NodeView", "RunOutcome", "E2E_REASONS"]

log = logging.getLogger(__name__)

ENCODER_AGREES = 0.25
"""a node failing the innovation gate whose encoder alone is within this fraction of the gate (1 dof)
is a spring-sensor fault: only the spring sensor is dropped, the pose stays measured"""


@dataclass
class CycleRecord:
    """What one run did, cycle by cycle (arrays filled by the controller)."""

    t: list[float] = field(default_factory=list)  # s, controller clock at SYNC
    tau: list[float] = field(default_factory=list)  # s, plan time of the SYNC
    p_plan: list[np.ndarray] = field(default_factory=list)
    p_est: list[np.ndarray] = field(default_factory=list)
    v_est: list[np.ndarray] = field(default_factory=list)
    lm: list[np.ndarray] = field(default_factory=list)  # m, encoders less their offsets (FK after the run)
    delta: list[np.ndarray] = field(default_factory=list)  # m, spring deflections (calibrated readings)
    lm_valid: list[np.ndarray] = field(default_factory=list)
    fm: list[np.ndarray] = field(default_factory=list)
    tension_pred: list[np.ndarray] = field(default_factory=list)  # [fa, fb] of Eq. 10
    force: list[bool] = field(default_factory=list)  # FORCE mode (the plan is running)


@dataclass(frozen=True, slots=True)
class NodeView:
    """One node as the controller last heard of it."""

    node: int
    state: State
    fault: Fault
    last_status: float | None
    """s, the master's clock at the node's last STATUS (None: never)."""


@dataclass(frozen=True, slots=True)
class CycleSnapshot:
    """One control cycle as it ended, for observers (telemetry, traces): values and copies,
    never the controller's own arrays. Positions in m, forces in N, times in s."""

    cycle: int
    t: float
    """controller clock at this cycle's SYNC"""
    bus_time: float
    """the bus master's clock when the cycle ended (node heartbeats are judged on it)"""
    tau: float
    """plan time of the SYNC"""
    mode: Mode
    p_plan: np.ndarray
    p_est: np.ndarray
    v_est: np.ndarray
    guard_s: float
    """the tension guard's time scale (1: on plan, 0: stopped)"""
    fm: np.ndarray
    """actuator forces applied during this period"""
    lm: np.ndarray
    """encoder positions received (m)"""
    delta: np.ndarray
    """spring deflections received (m)"""
    tension: np.ndarray
    """predicted cable forces [fa, fb] of Eq. 10 (NaN before FORCE)"""
    nodes: tuple[NodeView, ...]
    timing: CycleStats | None = None
    """the last 1000 cycles' timing (a copy), for observers that asked for it"""


Observer = Callable[[CycleSnapshot], None]


@dataclass(frozen=True)
class RunOutcome:
    """A run as it ended, for its summary and plots: the per-cycle record and the end state."""

    mech: Mechanism
    control: ControlSection
    record: CycleRecord
    stats: CycleStats
    cycles: int
    estop: SafetyStop | None
    guard_tripped_at: float | None
    """plan time (s) at which the tension guard acted (None: never)"""
    guard_time_scale: float
    guard_stopped: bool
    force_saturations: int
    """cycles whose forces were clipped to ``force_limit``"""
    sync_echo_cycles: int
    """cycles whose dt came from the bus's echo of the SYNC"""
    finished: bool
    """the plan ran to its end (or the guard stopped it)"""
    node_states: dict[int, str]
    node_faults: dict[int, str]
    node_rejects: dict[int, int]
    """per node: the controller's frames it refused for E2E (its STATUS Rejects)"""
    rejects: dict[str, int]
    """frames the controller refused, per reason"""
    gated: dict[int, int]
    """per node: cycles whose readings the innovation gate refused (not fused)"""
    innovation_max: dict[int, float]
    """per node: the largest innovation d² (chi-square, 2 dof) seen in FORCE"""


class Controller:
    """Cycle logic for ``traj`` on ``master``'s nodes; the driver owns the clock."""

    def __init__(self, master: BusMaster, traj: Trajectory, *, mech: Mechanism, control: ControlSection,
                 period: float, command_timeout: float,
                 clock: Callable[[], float] = time.perf_counter,
                 on_event: Callable[[str, dict[str, Any]], None] | None = None) -> None:
        """``period``: T (s); ``command_timeout``: the nodes' watchdog (s), the longest SYNC
        interval believed."""
        self.master, self.traj, self.clock = master, traj, clock
        self.mech, self.control = mech, control
        c = control
        self.T = period
        self._dt_max = max(10 * self.T, command_timeout)  # longest period believed (s)
        self.model = PointModel(self.mech)
        z = np.zeros(self.mech.d)
        control_law(self.model, z, z, np.zeros(self.mech.n), self.T, (z, z, z), (z, z, z), 1.0, 0.0, 0.0, 0.0)  # JIT
        sample2(traj, 0.0, 0.0)  # compile the plan's samplers now (numba), not in the first cycle
        sample1(traj, 0.0)
        self._friction = friction_table(c.carriage_friction, c.carriage_viscous, self.mech.n)
        n = self.mech.n
        # Sensor calibration ([control] encoder_offset, deflection_offset/gain): readings → lm, δ.
        self._lm_off = list(per_actuator(c.encoder_offset, n))
        self._de_off = list(per_actuator(c.deflection_offset, n))
        self._de_gain = list(per_actuator(c.deflection_gain, n))
        self.ekf = CableEKF(self.mech, self.T, c.sigma_lm, c.sigma_delta, c.process_accel, self.model,
                            c.cable_stiffness, backend=c.estimator, gate=c.innovation_gate,
                            friction=self._friction)
        if c.estimator == "compiled":  # and the fused cycle kernel (a first-call compile stalls for seconds)
            warm = CableEKF(self.mech, self.T, c.sigma_lm, c.sigma_delta, c.process_accel, self.model,
                            c.cable_stiffness)
            warm.reset(self.mech.p_ref)
            warm.predict(np.zeros(self.mech.n))
            ekf_and_law(self.model, warm.kernel_update(np.zeros(self.mech.n), np.zeros(self.mech.n)),
                        np.zeros(self.mech.n), self.T, (z, z, z), (z, z, z), 1.0, 0.0, 0.0, 0.0)
        self._corr = CorrectionShaping.from_control(self.mech.d, self.T, c.correction_slew,
                                                    cable_mode(self.mech, c.cable_stiffness), c.cable_notch_width)
        """the law's correction between cycles: notched at the cable mode, its change limited to ``correction_slew``"""
        self.guard = TensionGuard(c.tension_margin, c.guard_decel, c.guard_cycles)
        self.stats = CycleStats(self.T, c.deadline_factor)
        self.run_queue: Callable[[], float | None] | None = None
        """the loop thread's run-queue wait (s, cumulative; ``RunQueueMeter.read``), read at every
        SYNC to attribute deadline misses; None: not metered"""
        self._wait_mark: float | None = None
        self._period_wait: float | None = None
        self._misses = WindowCount(c.deadline_miss_window)
        self._e2e = WindowCount(c.e2e_error_window)
        self._rejects_seen = self._e2e_seen = 0  # the master's totals, as of the last cycle
        self.rec = CycleRecord()
        self.on_event = on_event or (lambda kind, info: None)
        self._observers: list[tuple[int, bool, Observer]] = []
        self.node_ids = sorted(master.nodes)
        n = self.mech.n
        self.fm_next = np.zeros(n)  # to be sent at the next SYNC
        self.fm_applied = np.zeros(n)  # sent at the last SYNC (applied during this period)
        self.fm_prev = np.zeros(n)  # sent at the SYNC before (applied during the last period)
        self.mode = Mode.HOLD
        self.tau = 0.0  # plan time at the last SYNC
        self.saturated = 0
        self.missing = {i: 0 for i in self.node_ids}
        self.cycles = 0
        self._last_wake: float | None = None  # the pacer's wake-ups: period statistics
        self._t_sync: float | None = None  # the last SYNC going out (clock): its time stamp, the plant's dt
        self._period: float | None = None
        self._send_dt: float | None = None
        self._echo_last: tuple[int, float] | None = None  # (cycle, bus time stamp) of the last SYNC's echo
        self.sync_echo_cycles = 0  # cycles whose dt came from the bus's time stamps
        self.finished = False
        self.expect_enabled = False  # the session enabled every node: any other state is a fault
        self._off_plan = 0  # consecutive cycles with |p̂ - plan| > tracking_limit
        self._gated_run = [0] * n  # per node: consecutive cycles its readings failed the innovation gate
        self.gated = [0] * n  # per node: cycles its readings were not fused (the gate refused them)
        self.innovation_max = [0.0] * n  # per node: the largest d² seen in FORCE
        self.estop: SafetyStop | None = None
        self.stopping: SafetyStop | None = None  # a category-1 stop in progress (the plan runs down, then ESTOP)
        self._stop_by: int | None = None  # the cycle by which that stop must have reached rest
        self._excluded: list[int] = []  # node indices no longer fused (failed the innovation gate: a stop is under way)
        self._dropped_delta: list[int] = []  # nodes whose spring sensor alone is no longer fused (its encoder is)
        self._p_fk = np.array(self.mech.p_ref, dtype=float)
        self.lm = np.zeros(n)
        self.delta = np.zeros(n)
        self._valid = np.zeros(n, dtype=bool)
        self._plan_next: np.ndarray | None = None
        self._zero = np.zeros(self.mech.d)  # read-only
        # Credibility bound of the estimate: the ball around the reference holding every pulley.
        self._r2 = float(max(np.max(np.sum(self.mech.a ** 2, axis=1)), np.max(np.sum(self.mech.b ** 2, axis=1))))

    # ------------------------------------------------------------------ cycle
    def sync(self, wake: float | None = None) -> None:
        """Send this cycle's CMD (the SYNC) with the forces computed last cycle.

        ``wake``: the instant the pacer started this cycle (the controller's clock), what the
        cycle's period statistics are measured between (the C baselines of
        ``scripts/bench_loop.py`` measure the same: their wake-ups); None reads the clock.
        The plant's time is another matter: the nodes sample and switch forces when the SYNC
        reaches them, so the ``dt`` the estimator and the plan advance by is the time between
        two SYNCs going out (:meth:`_sync_interval`), not between two wake-ups: a 1.5 ms
        preemption between the wake and the send, timed from the wakes, is a 1.5 ms error in
        ``dt`` twice over (±40 N of feedback at 1 m/s). Nothing but the send happens here, so
        the SYNC goes out at a steady phase of the period; how long it took to hand it to the
        bus is recorded (``CycleStats.sends``, wall time). A late FB of the previous SYNC is
        recognised by its counter (FBn echoes the CMD counter) and never fused as this cycle's."""
        w0 = time.perf_counter()
        now = self.clock() if wake is None else wake
        self.stats.starts.append(now)
        self._period = None if self._last_wake is None else now - self._last_wake
        self._last_wake = now
        self.fm_prev, self.fm_applied = self.fm_applied, self.fm_next.copy()
        forces = [0.0] * 3
        for k, i in enumerate(self.node_ids):
            forces[i - 1] = float(self.fm_applied[k]) if self.mode is Mode.FORCE else 0.0
        modes = self.master.modes(self.mode)
        t_send = self.clock()  # just before the send: what the bus's echo, if any, refines
        self.master.send_command(modes, forces)
        self.stats.sends.append(time.perf_counter() - w0)  # wall time, like compute
        if self.run_queue is not None:  # the run-queue wait over the period just ended (after the send)
            w = self.run_queue()
            self._period_wait = None if w is None or self._wait_mark is None else w - self._wait_mark
            self._wait_mark = w
        self._send_dt = None if self._t_sync is None else t_send - self._t_sync
        self._t_sync = t_send

    def _sync_interval(self) -> float | None:
        """Time (s) between the last two SYNCs going out: from the bus's time stamps of our
        own CMDs coming back where the bus gives them (``BusMaster.sync_echo``: the kernel's
        instant, unaffected by this process's scheduling after the send), else from the
        controller's clock just before each send (exact in lockstep, where it is the
        simulator's). An echo interval outside [0.2 T, the node watchdog] (a clock step) is
        not believed."""
        dt = self._send_dt
        echo = self.master.sync_echo
        if echo is not None and echo[0] == self.master.cycle:
            last, self._echo_last = self._echo_last, echo
            if last is not None and last[0] == echo[0] - 1:
                dt_echo = echo[1] - last[1]
                if 0.2 * self.T <= dt_echo <= self._dt_max:
                    self.sync_echo_cycles += 1
                    return dt_echo
        else:
            self._echo_last = None
        return dt

    def _health(self) -> None:
        m, c = self.master, self.control
        now, hb = m.clock(), m.heartbeat_timeout
        expect = self.expect_enabled
        for v in m.nodes.values():  # the common case in one pass; the checks below name the node
            if (v.state is State.FAULT or v.last_status is None or now - v.last_status > hb
                    or (expect and (v.state is not State.ENABLED or v.claimed_state is not None))):
                # Judge on everything the nodes sent: after a stall of this process the STATUS
                # frames saying why (their watchdog's FAULT) may still be queued, unread.
                m.drain()
                faults = m.faults()
                if faults:
                    i, f = next(iter(faults.items()))
                    raise SafetyStop(EstopReason.NODE_FAULT, f"node {i} reports FAULT/{f.name}")
                if expect:
                    left = {i: w.state.name for i, w in m.nodes.items() if w.state is not State.ENABLED}
                    left.update({i: f"{w.claimed_state.name} (a STATUS with a restarted counter: rebooted?)"
                                 for i, w in m.nodes.items() if w.claimed_state not in (None, State.ENABLED)})
                    if left:
                        i, st = next(iter(left.items()))
                        raise SafetyStop(EstopReason.NODE_STATE, f"node {i} left ENABLED without a command: {st}"
                                                                 + (f" (also {left})" if len(left) > 1 else ""))
                stale = m.stale_nodes()
                if stale:
                    raise SafetyStop(EstopReason.HEARTBEAT, f"no STATUS from node(s) {stale} for more than "
                                                            f"{m.heartbeat_timeout:g} s")
        # E2E failures both ways: frames the master rejected, and the controller's frames the
        # nodes rejected (their STATUS Rejects). One C-level sum; the E2E ones only when it moved.
        total = sum(m.rejects.values()) + m.node_e2e
        if total != self._rejects_seen:
            self._rejects_seen = total
            e2e = sum(m.rejects.get(r, 0) for r in E2E_REASONS) + m.node_e2e
            self._e2e.add(self.cycles, e2e - self._e2e_seen)
            self._e2e_seen = e2e
        if self._e2e.count and self._e2e.expire(self.cycles) > c.e2e_error_limit:
            self._stop(EstopReason.E2E_ERRORS, f"{self._e2e.count} frames failed E2E checks in the last "
                                                     f"{c.e2e_error_window} cycles (limit {c.e2e_error_limit}): "
                                                     f"controller {dict(m.rejects)}, nodes "
                                                     f"{ {i: v.node_rejects for i, v in m.nodes.items()} }")
        if self._misses.count and self._misses.expire(self.cycles) > c.deadline_miss_limit:
            self._stop(EstopReason.DEADLINE_MISSES, f"{self._misses.count} cycles over {c.deadline_factor:g}·T "
                                                          f"in the last {c.deadline_miss_window} "
                                                          f"(limit {c.deadline_miss_limit})")
        if max(self.missing.values()) >= c.feedback_timeout_cycles:
            for i, k in self.missing.items():
                if k >= c.feedback_timeout_cycles:
                    raise SafetyStop(EstopReason.FEEDBACK_TIMEOUT, f"no feedback from node {i} for {k} cycles")

    def _measure(self) -> tuple[list[bool], list[float]]:
        """Fill lm, δ from this cycle's feedback (readings less the sensors' offsets, deflection over its
        gain); returns (which nodes answered, lm as a list)."""
        lm, delta = self.lm.tolist(), self.delta.tolist()  # missing nodes keep their last values
        ok = [False] * len(self.node_ids)
        nodes, cycle = self.master.nodes, self.master.cycle
        for k, i in enumerate(self.node_ids):
            v = nodes[i]
            fb = v.feedback
            if v.feedback_cycle == cycle and fb is not None:
                lm[k] = fb.position - self._lm_off[k]
                delta[k] = (fb.deflection - self._de_off[k]) / self._de_gain[k]
                ok[k] = True
                self.missing[i] = 0
            else:
                self.missing[i] += 1
        self.lm[:], self.delta[:] = lm, delta
        return ok, lm

    def compute(self) -> None:
        """Everything after the feedback of this cycle arrived (or its deadline passed)."""
        t0 = time.perf_counter()  # compute time is always wall time (the clock may be simulated)
        c = self.control
        self.cycles += 1
        if self._last_wake is not None:
            inside = self.clock() - self._last_wake
            if inside > self.stats.wake_to_compute_max:
                self.stats.wake_to_compute_max = inside
        answered, lm_list = self._measure()  # scalar checks in Python: numpy reductions cost µs each
        valid = self._valid = np.array(answered)
        if self.stats.add_period(self._period, self._period_wait):
            self._misses.add(self.cycles)
        # The time between the last two SYNCs sent, within [0.2 T, the node watchdog]: a stall
        # is integrated as long as it was (the plant kept moving), a glitch in the clock is not
        # believed.
        sync_dt = self._sync_interval()
        dt = self.T if sync_dt is None else min(max(sync_dt, 0.2 * self.T), self._dt_max)
        if self.mode is Mode.FORCE and abs(dt - self.T) > 1e-3 * self.T:
            # The plan is a function of time: a SYNC that went out late is at plan time
            # τ + s·period, not τ + s·T (the plant moved on under the held forces; without
            # this a stall of δ leaves a tracking error of |ṗ|·δ, 1 mm per 2 ms at 0.5 m/s).
            self.tau += self.guard.s * (dt - self.T)
            self._plan_next = None
        if not all(answered):
            self.stats.late_feedback += 1
        self._health()
        if self.stopping is not None:
            for k in self._excluded:
                valid[k] = False
            if self._stop_by is not None and self.cycles > self._stop_by:
                raise SafetyStop(self.stopping.reason, f"{self.stopping.detail}; the controlled stop did not reach "
                                                       f"rest within {self._stop_time():.2f} s", category=0)
        for k, ok in enumerate(answered):
            if ok and abs(lm_list[k]) > c.stroke_limit:
                raise SafetyStop(EstopReason.STROKE, f"actuator {self.node_ids[k]} at {lm_list[k]:.4f} m, "
                                                     f"beyond stroke_limit {c.stroke_limit:g} m")
        if not self.ekf.initialised:
            if valid.all():
                self._p_fk = forward(self.mech, self.lm, self._p_fk)
            if not valid.all():
                nan = np.full(self.mech.d, np.nan)
                self._record(self.tau, sample1(self.traj, self.tau)[0], nan, nan, None)
                self._finish_compute(t0)
                return
            self.ekf.reset(self._p_fk)
        else:
            # fm_prev: the forces applied over the last period (in HOLD: the static forces
            # at the estimate, which is what the position-holding actuators exert).
            self.ekf.predict(self.fm_prev, dt)
            if self.mode is Mode.FORCE and self.ekf.backend == "compiled":
                return self._force_cycle(t0, valid)  # EKF update + law in one kernel
            self.ekf.update(self.lm, self.delta, valid)
            self._gate_check()
        p_hat, v_hat = self._estimate()
        if self.mode is not Mode.FORCE:
            zero = self._zero
            self.fm_next = self.model.terms(p_hat, zero, zero).fm  # for the EKF only: HOLD sends 0 N
            self._record(self.tau, sample1(self.traj, self.tau)[0], p_hat, v_hat, None)
            self._finish_compute(t0)
            return
        plan = self._plan()
        fm, fa, fb = control_law(self.model, p_hat, v_hat, self.fm_applied, self.T, plan[1], plan[2],
                                 self.guard.s, self.guard.sdot, c.kp, c.kd, self.ekf.bias, self._friction, self._corr)
        self._apply_law(t0, plan, p_hat, v_hat, fm, fa, fb)

    def _stop(self, reason: EstopReason, detail: str) -> None:
        """A supervision check failed: a category-0 reason (or any outside FORCE) raises
        SafetyStop (ESTOP now); a category-1 reason starts a controlled stop, once."""
        stop = SafetyStop(reason, detail)
        if stop.category == 0:
            raise stop
        if self.stopping is not None:
            return  # the controlled stop under way already answers it
        if self.mode is not Mode.FORCE:
            raise stop  # nothing moving to run down
        self.begin_controlled_stop(stop)

    def _stop_time(self) -> float:
        """s: the longest a controlled stop may take (the run-down at a tenth of ``guard_decel``
        from full speed would take ten times 1/guard_decel; a stop still moving after twice the
        nominal time plus 0.5 s is not under control)."""
        return 2.0 / self.control.guard_decel + 0.5

    def begin_controlled_stop(self, stop: SafetyStop) -> None:
        """Category 1: run the plan down to rest (Eq. 10 checked every cycle, :meth:`_stopping_law`),
        then the session sends the ESTOP with ``stop``'s reason."""
        self.stopping = stop
        self._stop_by = self.cycles + int(math.ceil(self._stop_time() / self.T))
        self.guard.trip(self.tau)
        self.on_event("controlled_stop", {"reason": stop.reason.name.lower(), "detail": stop.detail, "tau": self.tau})
        log.error("controlled stop (%s): %s; running the plan down to rest", stop.reason.name.lower(), stop.detail)

    def _gate_check(self) -> None:
        """The innovation gate's verdict of this update (``CableEKF.innovation``): a node refused
        ``innovation_cycles`` cycles in a row is a sensor or plant the model no longer explains
        (frozen or jumping encoder, slipping carriage, broken cable): SafetyStop. One refused
        reading is only counted (it was not fused)."""
        d2 = self.ekf.innovation.tolist()
        gate, limit = self.ekf.gate, self.control.innovation_cycles
        force = self.mode is Mode.FORCE
        for k in range(len(self.node_ids)):
            v = d2[k]
            if v != v:  # NaN: no feedback this cycle, nothing judged
                continue
            if force and v > self.innovation_max[k]:
                self.innovation_max[k] = v
            if v <= gate:
                self._gated_run[k] = 0
                continue
            self.gated[k] += 1
            self._gated_run[k] += 1
            if self._gated_run[k] >= limit:
                run, self._gated_run[k] = self._gated_run[k], 0
                # The node's encoder still agrees (1 dof): its spring sensor is the one at fault (off
                # calibration, broken spring); only it is dropped and the encoders keep the pose. The
                # spring sensors are the only redundancy (n encoders for d = n axes): with every one
                # dropped a slack or broken cable can no longer be told from a sensor, which is blind.
                if k not in self._excluded and k not in self._dropped_delta:
                    d2_lm, d2_de = self.ekf.reading_d2(k, float(self.lm[k]), float(self.delta[k]))
                    if d2_lm <= gate * ENCODER_AGREES and d2_de > d2_lm:
                        self._dropped_delta.append(k)
                        self.ekf.drop_deflection(k)
                        if len(self._dropped_delta) == len(self.node_ids):
                            raise SafetyStop(EstopReason.INNOVATION,
                                             f"the spring readings of every node failed the innovation gate (the "
                                             f"last: node {self.node_ids[k]}, d² {v:.3g}): with none left a slack "
                                             "or broken cable cannot be told from a sensor fault", category=0)
                        self._stop(EstopReason.INNOVATION,
                                   f"node {self.node_ids[k]}: the spring reading (δ {self.delta[k]:.5f} m) failed the "
                                   f"innovation gate {run} cycles in a row (d² {v:.3g} > innovation_gate {gate:g}; "
                                   f"its encoder agrees, d² {d2_lm:.2g}): no longer fused, the encoders steer the "
                                   "stop (spring sensor off calibration, broken spring?)")
                        continue
                if k not in self._excluded:
                    self._excluded.append(k)
                if len(self._excluded) == len(self.node_ids):  # no reading left to steer by: blind
                    raise SafetyStop(EstopReason.INNOVATION, f"the readings of every node failed the innovation "
                                                             f"gate (the last: node {self.node_ids[k]}, d² {v:.3g}): "
                                                             "the estimate has nothing left to go by", category=0)
                self._stop(EstopReason.INNOVATION,
                                 f"node {self.node_ids[k]}: encoder and spring readings (lm {self.lm[k]:.5f} m, "
                                 f"δ {self.delta[k]:.5f} m) failed the innovation gate {run} cycles "
                                 f"in a row (d² {v:.3g} > innovation_gate {gate:g}): the model no longer explains "
                                 f"them (frozen or jumping encoder, slipping carriage, broken cable?)")

    def _estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """``p̂, v̂`` (copies), or SafetyStop if the estimate is not credible."""
        x_hat = self.ekf.x
        p_hat, v_hat = x_hat[: self.mech.d].copy(), x_hat[self.mech.d:].copy()
        self._credible(p_hat)
        return p_hat, v_hat

    def _credible(self, p_hat: np.ndarray) -> None:
        """SafetyStop unless ``p̂`` lies inside the ball holding every pulley."""
        r2 = 0.0
        for x in p_hat.tolist():  # scalar Python: a numpy dot of 2-3 elements costs a microsecond
            r2 += x * x
        if not r2 < self._r2:  # also False for NaN
            raise SafetyStop(EstopReason.ESTIMATE, f"estimate {np.round(p_hat, 4).tolist()} m is not credible")

    def _plan(self) -> tuple[np.ndarray, Triple, Triple]:
        """(plan at this SYNC, plan at the next SYNC, plan mid-way through the hold interval),
        time-scaled by the guard."""
        s, tau = self.guard.s, self.tau
        plan_k = self._plan_next if self._plan_next is not None else sample1(self.traj, tau)[0]
        ref, mid = sample2(self.traj, tau + s * self.T, tau + 1.5 * s * self.T)
        return plan_k, ref, mid

    def _force_cycle(self, t0: float, valid: np.ndarray) -> None:
        """FORCE mode, compiled backend: EKF update and the control law in one kernel call."""
        c = self.control
        plan = self._plan()
        args = self.ekf.kernel_update(self.lm, self.delta, valid)
        fm, fa, fb, p_hat, v_hat = ekf_and_law(self.model, args, self.fm_applied, self.T, plan[1], plan[2],
                                               self.guard.s, self.guard.sdot, c.kp, c.kd, self._corr)
        self._gate_check()
        self._credible(p_hat)  # refuses a non-credible estimate before its forces are used
        self._apply_law(t0, plan, p_hat, v_hat, fm, fa, fb)

    def _apply_law(self, t0: float, plan: tuple[np.ndarray, Triple, Triple], p_hat: np.ndarray,
                   v_hat: np.ndarray, fm: np.ndarray, fa: np.ndarray, fb: np.ndarray) -> None:
        """Guard, limits and bookkeeping of the forces the law gave for the next SYNC."""
        c = self.control
        g = self.guard
        tau_k = self.tau
        tau1 = self.tau + g.s * self.T
        plan_k, ref = plan[0], plan[1]
        self._plan_next = ref[0]
        e2 = 0.0
        for a, b in zip(p_hat.tolist(), plan_k.tolist()):
            e2 += (a - b) * (a - b)
        if e2 > c.tracking_limit * c.tracking_limit:
            self._off_plan += 1
            if self._off_plan >= c.tracking_cycles:
                self._stop(EstopReason.TRACKING, f"estimate {np.round(p_hat, 4).tolist()} m is "
                                                       f"{math.sqrt(e2) * 1e3:.1f} mm from the plan for "
                                                       f"{self._off_plan} cycles (tracking_limit "
                                                       f"{c.tracking_limit * 1e3:g} mm)")
        else:
            self._off_plan = 0
        sdot_next = None
        if g.tripped_at is not None and g.s > 0.0:
            fm, fa, fb, sdot_next = self._stopping_law(plan, p_hat, v_hat, fm, fa, fb)
        self._corr.commit()  # this cycle's correction is the next one's reference (once, whatever ran)
        fm_list = fm.tolist()
        tension = np.concatenate((fa, fb))
        t_list = tension.tolist()
        tmin = min(t_list)
        if not math.isfinite(sum(fm_list) + sum(t_list)):  # a NaN or inf anywhere makes it NaN or inf
            raise SafetyStop(EstopReason.ESTIMATE, f"control law gave non-finite forces at estimate "
                                                   f"{np.round(p_hat, 4).tolist()} m (singular geometry?)")
        was_tripped = g.tripped_at is not None
        g.update(tmin, self.T, self.tau, sdot_next)
        if g.tripped_at is not None and not was_tripped:
            self.on_event("guard", {"tau": self.tau, "predicted_min_tension": tmin, "margin": g.margin})
            log.warning("tension guard: predicted %.3g N < margin %.3g N at plan t = %.3f s; slowing to a stop",
                        tmin, g.margin, self.tau)
        lim = c.force_limit
        if max(fm_list) > lim or min(fm_list) < -lim:
            self.saturated += 1
            fm = np.clip(fm, -lim, lim)
        self.fm_next = fm
        self.tau = tau1
        if self.tau >= self.traj.duration or g.stopped:
            self.finished = True
        self._record(tau_k, plan_k, p_hat, v_hat, tension)
        self._finish_compute(t0)

    def _stopping_law(self, plan: tuple[np.ndarray, Triple, Triple], p_hat: np.ndarray, v_hat: np.ndarray,
                      fm: np.ndarray, fa: np.ndarray, fb: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """The run-down's rate ``ṡ`` (1/s, < 0) for this cycle and the law's forces at it.

        The plan's acceleration under the time scale is ``p''s² + p'ṡ``: Eq. 11's ``fm`` and
        Eq. 10's ``fa, fb`` are affine in ``ṡ``. Evaluated at ``ṡ = 0`` and at the wanted
        rate (``-guard_decel``, reached and left at a bounded ``s̈`` over ``guard_ramp``: a step
        in the plan's acceleration excites the lightly damped cable mode, which slackens a
        cable that Eq. 10 predicts taut), the steepest ``ṡ`` whose predicted cable forces all
        stay ≥ ``tension_margin`` follows exactly; it is never less than a tenth of the wanted
        rate (the stop always ends; the stop's deadline e-stops one that does not)."""
        c, g = self.control, self.guard
        jerk = c.guard_decel / c.guard_ramp  # 1/s²: the rate builds up and fades over guard_ramp
        # ṡ from its last value at most jerk·T steeper, and no steeper than lets it fade to 0
        # exactly as s reaches 0 (|ṡ| ≤ √(2·jerk·s)): the plan's acceleration has no steps.
        want = -min(c.guard_decel, -g.sdot + jerk * self.T, math.sqrt(2.0 * jerk * g.s), g.s / self.T)

        def law(sdot: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            return control_law(self.model, p_hat, v_hat, self.fm_applied, self.T, plan[1], plan[2], g.s, sdot,
                               c.kp, c.kd, self.ekf.bias, self._friction, self._corr)

        m0, a0, b0 = law(0.0)
        mw, aw, bw = (fm, fa, fb) if g.sdot == want else law(want)
        t0, tw = np.concatenate((a0, b0)), np.concatenate((aw, bw))
        x = want
        margin = c.tension_margin
        for t0_i, tw_i in zip(t0.tolist(), tw.tolist()):
            if tw_i < margin and tw_i < t0_i:  # this cable loses force as the stop steepens
                x = max(x, want * (t0_i - margin) / (t0_i - tw_i))
        x = min(max(x, want), 0.1 * want)
        f = x / want
        return m0 + f * (mw - m0), a0 + f * (aw - a0), b0 + f * (bw - b0), x

    def _record(self, tau: float, plan: np.ndarray, p_hat: np.ndarray, v_hat: np.ndarray,
                tension: np.ndarray | None) -> None:
        r = self.rec
        r.t.append(self.clock() if self._t_sync is None else self._t_sync)
        r.tau.append(tau)
        r.force.append(self.mode is Mode.FORCE)
        r.p_plan.append(plan)
        r.p_est.append(p_hat)
        r.v_est.append(v_hat)
        r.lm.append(self.lm.copy())
        r.delta.append(self.delta.copy())
        r.lm_valid.append(self._valid.copy())
        r.fm.append(self.fm_applied.copy())
        r.tension_pred.append(np.full(2 * self.mech.n, np.nan) if tension is None else tension)

    def _finish_compute(self, t0: float) -> None:
        self.stats.computes.append(time.perf_counter() - t0)
        self._cycle_end()
        if self._observers:
            self._notify()

    def _cycle_end(self) -> None:
        """The cycle's work is over (computed, or stopped): its wake-to-end time on the
        controller's clock into ``CycleStats.wake_to_end_max``."""
        if self._last_wake is not None:
            span = self.clock() - self._last_wake
            if span > self.stats.wake_to_end_max:
                self.stats.wake_to_end_max = span

    # ------------------------------------------------------------ observers
    def observe(self, fn: Observer, every: int = 1, timing: bool = False) -> None:
        """Call ``fn(snapshot)`` at the end of every ``every``-th cycle (in the cycle: ``fn``
        must be O(1) and never do I/O); ``timing``: with the last 1000 cycles' timing."""
        self._observers.append((max(1, int(every)), timing, fn))

    def snapshot(self, timing: bool = False) -> CycleSnapshot:
        """This cycle as it ended (copies)."""
        r = self.rec
        nodes = tuple(NodeView(i, v.state, v.fault, v.last_status) for i, v in self.master.nodes.items())
        return CycleSnapshot(self.cycles, r.t[-1] if r.t else 0.0, self.master.clock(), r.tau[-1] if r.tau else 0.0,
                             self.mode, r.p_plan[-1], r.p_est[-1], r.v_est[-1], self.guard.s, r.fm[-1],
                             self.lm.copy(), self.delta.copy(), r.tension_pred[-1], nodes,
                             self.stats.tail(1000) if timing else None)

    def _notify(self) -> None:
        k = self.cycles
        snap = None
        for every, timing, fn in self._observers:
            if k % every == 0 and self.rec.t:
                if snap is None or (timing and snap.timing is None):
                    snap = self.snapshot(timing)
                fn(snap)

    # ---------------------------------------------------------------- phases
    def start_force(self) -> None:
        """Switch from HOLD to FORCE at the estimated pose (first forces: Eq. 11 at rest there)."""
        self.mode = Mode.FORCE
        self.ekf.reset_bias()  # the disturbance estimate starts in FORCE, from none
        self.ekf.bias_bandwidth = self.control.disturbance_bandwidth
        self.tau = 0.0
        self._plan_next = None
        p = sample1(self.traj, 0.0)[0]
        self.fm_next = self.model.terms(p, np.zeros(self.mech.d), np.zeros(self.mech.d)).fm
        self.on_event("force", {"p": self.ekf.p.tolist()})

    def do_estop(self, stop: SafetyStop) -> None:
        """ESTOP frame (3×) with ``stop``'s reason; a stop that overtook a controlled one names both."""
        if self.stopping is not None and stop is not self.stopping:
            stop.overtook = self.stopping.reason
            stop.detail += (f" (during the controlled stop for {self.stopping.reason.name.lower()}: "
                            f"{self.stopping.detail})")
        self._cycle_end()  # a stall in the cycle that stopped shows in no period
        self.estop = stop
        self.master.estop(int(stop.reason))
        self.on_event("estop", {"reason": stop.reason.name.lower(), "detail": stop.detail})
        log.error("E-STOP: %s", stop)

    def nodes_safe(self) -> bool:
        return all(v.state in (State.READY, State.FAULT, State.BOOT) for v in self.master.nodes.values())

    def outcome(self) -> RunOutcome:
        """The run so far (copies of the end state; the record itself is shared)."""
        m, g = self.master, self.guard
        return RunOutcome(self.mech, self.control, self.rec, self.stats, self.cycles, self.estop, g.tripped_at,
                          g.s, g.stopped, self.saturated, self.sync_echo_cycles, self.finished,
                          {i: v.state.name for i, v in m.nodes.items()}, {i: v.fault.name for i, v in m.nodes.items()},
                          {i: v.node_rejects for i, v in m.nodes.items()}, m.rejects.as_dict(),
                          dict(zip(self.node_ids, self.gated)), dict(zip(self.node_ids, self.innovation_max)))

    def fault_summary(self) -> dict[int, str]:
        return {i: v.fault.name for i, v in self.master.nodes.items() if v.fault is not Fault.NONE}
